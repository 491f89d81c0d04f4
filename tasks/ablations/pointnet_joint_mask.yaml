# Single-step table row "PointNet++ Joint Mask" (ablation): the PointNet++ CVAE (set
# abstraction encoder and decoder), joint latent, mask subgoals as for the GAT model.
#   rpo eval single-step --skill grasp_reorient --ablation tasks/ablations/pointnet_joint_mask.yaml
label: PointNet++ Joint Mask
sampler: pointnet_cvae
settings:
  variant: pointnet
  torch_threads: 1   # one intra-op thread per worker: two workers share the cores without stalls
