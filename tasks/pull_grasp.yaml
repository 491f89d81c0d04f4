# pull_grasp — P→G: pull a box into the reorientation region, then grasp and reorient it.
#
# A 7 × 10 × 8 cm box lies on the table out to the robot's right, too far from the
# front-centre of the table for both palms to grasp it. The right palm first pulls it
# (planar subgoal sampled from the cloud), then both palms squeeze two opposite faces,
# lift, roll it by 90° and place it on another face. The last subgoal is computed by the
# planner from the goal; only its contacts are sampled.
#
#   rpo run tasks/pull_grasp.yaml
#
# Samplers: the heuristic. The learned gat_cvae (with the models of models/wide/) finds no
# plan in 150 s: its pull subgoals spread about half as wide as its training data's
# (3 cm against 6 cm per axis), so few pulls bring the box into the reorient region
# (24,368 precondition rejections).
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
samplers: {default: heuristic}
planner: {k_max: 10, timeout_s: 300, seed: 0}
