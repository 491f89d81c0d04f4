# grasp_pull — G→P: reorient a box in place, then pull it to a goal out to the right.
#
# The box starts in the reorientation region at the front-centre of the table. Both palms
# grasp it and put it down on another face; the right palm then pulls it to the goal,
# which neither palm could reach while reorienting.
#
#   rpo run tasks/grasp_pull.yaml
#
# Samplers: the heuristic. The learned gat_cvae (with the models of models/wide/) plans
# in 5 s and its grasp-reorient executes within 0.2 cm, but the final pull, which must
# also turn the box by 34 deg, slides it without turning it (3.1 cm / 36 deg off).
name: grasp_pull
backend: pybullet
surfaces:
  - {name: table, kind: table}
object:
  shape: {type: cuboid, size: [0.08, 0.09, 0.07]}
  start: {surface: table, xy: [0.37, 0.0], yaw_deg: 10}
goal:
  stable: {surface: table, xy: [0.42, -0.18], yaw_deg: -20, rpy_deg: [0, 90, 0]}
skeleton: [grasp_reorient, pull_right]
samplers: {default: heuristic}
planner: {k_max: 10, timeout_s: 300, seed: 0}
