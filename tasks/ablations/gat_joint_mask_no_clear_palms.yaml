# Ablation of a post-processing step of the learned sampler: "GAT Joint Mask" with the
# palms of a fixed-subgoal step (the skeleton's last) used as predicted, not turned in-plane
# until they clear the surfaces at the start and the goal (fixed_subgoal_clear_palms off).
# Compare with gat_joint_mask.yaml on the multi-step protocol, where the last step's
# subgoal is fixed:
#   rpo eval multistep --ablation tasks/ablations/gat_joint_mask.yaml,tasks/ablations/gat_joint_mask_no_clear_palms.yaml
label: GAT Joint Mask, palms as predicted
sampler: gat_cvae
settings:
  variant: joint_mask
  fixed_subgoal_clear_palms: false
  torch_threads: 1   # one intra-op thread per worker: two workers share the cores without stalls
