# Ablation of a post-processing step of the learned sampler: "GAT Joint Mask" with its
# palm contacts used as decoded, not turned flat onto the face each palm's normal line
# meets (align_contacts off). Compare with gat_joint_mask.yaml on the multi-step protocol:
#   rpo eval multistep --ablation tasks/ablations/gat_joint_mask.yaml,tasks/ablations/gat_joint_mask_no_align.yaml
label: GAT Joint Mask, no contact alignment
sampler: gat_cvae
settings:
  variant: joint_mask
  align_contacts: false
  torch_threads: 1   # one intra-op thread per worker: two workers share the cores without stalls
