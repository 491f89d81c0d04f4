# pull_grasp_pull — P→G→P: the paper's introductory example.
#
# A box lies on the right of the table and must end on a different face further out on
# the right. The right palm pulls it to the front-centre, both palms reorient it there,
# and the right palm pulls it to the goal.
#
#   rpo run tasks/pull_grasp_pull.yaml
#
# Samplers: the learned gat_cvae for every step, as in pull_grasp: the grasp-reorient
# model of models/wide/ and the pulls' latents drawn from N(0, 3² I). Measured on this
# task (rpo run ... --seed S, two at a time):
#   gat_cvae, seeds 0-4: 5 of 5 succeed, plans in 9-89 s, final errors 0.02-0.2 cm (seed 4
#     after one replan: its grasp-reorient ended 30 deg off);
#   heuristic (--set samplers.default=heuristic), seeds 0-4: 5 of 5, plans in 1-24 s.
# At N(0, 2² I) the learned sampler found no plan in 150 s (seed 0), nor at N(0, I):
# few pulls reach the reorient region (21,089 precondition rejections in 120 s). The
# goal pitches the box (rpy 0, 90, 0); until this version it rolled it sideways
# (rpy 90, 0, 0), which the learned grasp-reorient does not propose (see pull_grasp).
# Re-measured after the robot's convex-hull collision model, 8 start configurations in
# FeasibleMotion and the tie-aware choice of the goal's symmetric equivalents (seed 0 only):
#   gat_cvae: pybullet plan 154-159 s, 0.04-0.15 cm; SAPIEN (--set backend=sapien) plan
#   69 s, 0.14 cm / 0.5 deg. (Between the collision-model change and the tie fix seed 0
#   found no plan in 300 s.) The 5-seed sweep above is from before these changes.
name: pull_grasp_pull
backend: pybullet
surfaces:
  - {name: table, kind: table}
object:
  shape: {type: cuboid, size: [0.08, 0.10, 0.07]}
  start: {surface: table, xy: [0.45, -0.22], yaw_deg: 40}
goal:
  stable: {surface: table, xy: [0.45, -0.2], yaw_deg: -30, rpy_deg: [0, 90, 0]}
skeleton: [pull_right, grasp_reorient, pull_right]
samplers:
  default: gat_cvae
  settings:
    gat_cvae:
      checkpoints: {grasp_reorient: wide/joint_mask/grasp_reorient}
      latent_scale: {pull_right: 3}
planner: {k_max: 10, timeout_s: 300, seed: 0}
