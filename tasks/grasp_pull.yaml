# grasp_pull — G→P: reorient a box in place, then pull it to a goal out to the right.
#
# The box starts in the reorientation region at the front-centre of the table. Both palms
# grasp it and put it down on another face; the right palm then pulls it to the goal,
# which neither palm could reach while reorienting.
#
#   rpo run tasks/grasp_pull.yaml
#
# Samplers: the learned gat_cvae for both steps (the shipped models of models/joint_mask/).
# Measured on this task (rpo run ... --seed S, two runs at a time):
#   gat_cvae, seeds 0-5: 6 of 6 succeed, plans in 5 s, final errors 0.06-0.7 cm and under
#     2 deg. Before the sampler settled its registered subgoals flat (settle_subgoals), 3
#     of 6: the final pull, planned on a grasp-reorient result tilted by 2-5 deg, met the
#     real top face tilted and the box spun under the palm (22-30 deg off).
#   heuristic (--set samplers.default=heuristic), seeds 0-5: 4 of 6 succeed, plans in 2-6 s
#     (seeds 2 and 5: the grasp-reorient executes 90-100 deg off).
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
planner: {k_max: 10, timeout_s: 300, seed: 0}
