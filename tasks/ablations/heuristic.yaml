# Single-step table row "Heuristic": the paper's hand-designed baseline sampler
# (appendix "Baseline Uniform Sampler Heuristics"), with its default settings.
#   rpo eval single-step --skill grasp_reorient --ablation tasks/ablations/heuristic.yaml
label: Heuristic
sampler: heuristic
settings: {}
