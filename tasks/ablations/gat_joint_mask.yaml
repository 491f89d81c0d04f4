# Single-step table row "GAT Joint Mask" (the paper's method): one GAT-CVAE with a single
# latent for the subgoal, the contacts and the mask; grasp-reorient / pick-place subgoals
# from the predicted mask registered onto the surface with ICP.
#   rpo eval single-step --skill grasp_reorient --ablation tasks/ablations/gat_joint_mask.yaml
label: GAT Joint Mask
sampler: gat_cvae
settings:
  variant: joint_mask
  torch_threads: 1   # one intra-op thread per worker: two workers share the cores without stalls
