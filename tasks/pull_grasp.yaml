# pull_grasp — P→G: pull a box into the reorientation region, then grasp and reorient it.
#
# A 7 × 10 × 8 cm box lies on the table out to the right, too far from the front-centre
# of the table for both palms to grasp it. The right palm first pulls it (planar subgoal
# sampled from the cloud), then both palms squeeze two opposite faces, lift, pitch it
# forward by 90° and place it on another face. The last subgoal is computed by the
# planner from the goal; only its contacts are sampled.
#
#   rpo run tasks/pull_grasp.yaml
#
# Samplers: the learned gat_cvae for both steps, with the grasp-reorient model of
# models/wide/ and the pull's latents drawn from N(0, 3² I): at the paper's N(0, I) the
# trained pull model's subgoals spread about half as wide as its data's (3 cm against 6 cm
# per axis), and few pulls reach the reorient region (seed 0: no plan in 150 s, 32,315
# precondition rejections). Measured on this task (rpo run ... --seed S, two at a time):
#   gat_cvae, seeds 0-4: 5 of 5 succeed, plans in 3-11 s, final errors 0.07-0.2 cm
#     (with N(0, 2² I): also 5 of 5, plans in 9-28 s);
#   heuristic (--set samplers.default=heuristic), seeds 0-4: 5 of 5, plans in 1-4 s.
# The goal pitches the box (rpy 0, 90, 0). Until this version it rolled it sideways
# (rpy 90, 0, 0), which needs the palms on the near and far faces: the learned
# grasp-reorient models, trained like the paper's on grasps across the left and right
# faces, propose none of those (0 of 100 feasible at a node the heuristic solved).
name: pull_grasp
backend: pybullet
surfaces:
  - {name: table, kind: table}
object:
  shape: {type: cuboid, size: [0.07, 0.10, 0.08]}
  start: {surface: table, xy: [0.42, -0.2], yaw_deg: 25}
goal:
  stable: {surface: table, xy: [0.37, 0.0], yaw_deg: 0, rpy_deg: [0, 90, 0]}
skeleton: [pull_right, grasp_reorient]
samplers:
  default: gat_cvae
  settings:
    gat_cvae:
      checkpoints: {grasp_reorient: wide/joint_mask/grasp_reorient}
      latent_scale: {pull_right: 3}
planner: {k_max: 10, timeout_s: 300, seed: 0}
