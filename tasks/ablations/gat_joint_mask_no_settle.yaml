# Ablation of a post-processing step of the learned sampler: "GAT Joint Mask" with its
# registered grasp-reorient / pick-place subgoals used as registered, not turned flat onto
# the surface (settle_subgoals off). Compare with gat_joint_mask.yaml on the multi-step
# protocol, where settling is meant to help:
#   rpo eval multistep --ablation tasks/ablations/gat_joint_mask.yaml,tasks/ablations/gat_joint_mask_no_settle.yaml
label: GAT Joint Mask, no settling
sampler: gat_cvae
settings:
  variant: joint_mask
  settle_subgoals: false
  torch_threads: 1   # one intra-op thread per worker: two workers share the cores without stalls
