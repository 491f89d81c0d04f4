# grasp_pull — G→P: reorient a box in place, then pull it to a goal out to the right.
#
# The box starts in the reorientation region at the front-centre of the table. Both palms
# grasp it and put it down on another face; the right palm then pulls it to the goal,
# which neither palm could reach while reorienting.
#
#   rpo run tasks/grasp_pull.yaml
#
# Samplers: the learned gat_cvae for both steps (the shipped models of models/joint_mask/).
# Measured on this task (rpo run ... --seed S):
#   gat_cvae, seeds 0-5: plans in 3-4 s for all six; 3 of 6 succeed (seeds 2, 3, 4). In the
#     other three the grasp-reorient executes within 0.3 cm, but the final pull, which must
#     also turn the box by 25-30 deg, slides it without turning it fully (22-30 deg off).
#   heuristic (--set samplers.default=heuristic), seeds 0-5: 4 of 6 succeed, plans in 2-6 s
#     (seeds 2 and 5: the grasp-reorient executes 90-100 deg off).
# The task runs seed 4 of the learned sampler: final error about 0.2 cm / 3.5 deg.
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
samplers: {default: gat_cvae}
planner: {k_max: 10, timeout_s: 300, seed: 4}
