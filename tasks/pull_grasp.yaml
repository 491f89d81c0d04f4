# pull_grasp — P→G: pull a box into the reorientation region, then grasp and reorient it.
#
# A 7 × 10 × 8 cm box lies on the table out to the right, too far from the front-centre
# of the table for both palms to grasp it. The right palm first pulls it (planar subgoal
# sampled from the cloud), then both palms squeeze two opposite faces, lift, roll it
# sideways by 90° and place it on another face. The last subgoal is computed by the
# planner from the goal; only its contacts are sampled.
#
#   rpo run tasks/pull_grasp.yaml
#
# The goal rolls the box sideways (rpy 90, 0, 0): the palms squeeze its near and far faces
# (as seen from the robot) and turn it about the robot's x axis.
#
# Sampler: the hand-written heuristic. The shipped learned grasp-reorient models were
# trained, like the paper's, on grasps across the left and right faces (pitches) and
# propose no roll: with gat_cvae (--set samplers.default=gat_cvae) seed 0 finds no plan in
# 120 s (5,070 grasp samples, none feasible). Retraining on data with every grasp axis is
# the issue "Learned samplers that beat the heuristic"; until then this task names the
# sampler that can do it. Measured (rpo run tasks/pull_grasp.yaml --seed S, convex-hull
# collision model, 8 start configurations in FeasibleMotion):
#   heuristic, seeds 0-4: 5 of 5 succeed, plans in 1.5-15 s, final errors 0.06-0.11 cm.
# From the previous version to this one, the goal went from a pitch (rpy 0, 90, 0, chosen
# because the learned models can pitch) back to the roll it had first.
name: pull_grasp
backend: pybullet
surfaces:
  - {name: table, kind: table}
object:
  shape: {type: cuboid, size: [0.07, 0.10, 0.08]}
  start: {surface: table, xy: [0.42, -0.2], yaw_deg: 25}
goal:
  stable: {surface: table, xy: [0.37, 0.0], yaw_deg: 0, rpy_deg: [90, 0, 0]}
skeleton: [pull_right, grasp_reorient]
samplers:
  default: heuristic
  settings:
    # used with --set samplers.default=gat_cvae
    gat_cvae:
      checkpoints: {grasp_reorient: wide/joint_mask/grasp_reorient}
      latent_scale: {pull_right: 3}
planner: {k_max: 10, timeout_s: 300, seed: 0}
