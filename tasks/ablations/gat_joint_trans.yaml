# Single-step table row "GAT Joint Trans" (ablation): one GAT-CVAE, no mask; the predicted
# subgoal transform T_o is used directly.
#   rpo eval single-step --skill grasp_reorient --ablation tasks/ablations/gat_joint_trans.yaml
label: GAT Joint Trans
sampler: gat_cvae
settings:
  variant: joint_trans
  torch_threads: 1   # one intra-op thread per worker: two workers share the cores without stalls
