# Single-step table row "GAT Indep Mask" (ablation): two GAT-CVAEs with their own latents,
# one for (T_o, X_mask), one for the contacts T_pc, sampled independently.
#   rpo eval single-step --skill grasp_reorient --ablation tasks/ablations/gat_indep_mask.yaml
label: GAT Indep Mask
sampler: gat_cvae
settings:
  variant: indep_mask
  torch_threads: 1   # one intra-op thread per worker: two workers share the cores without stalls
