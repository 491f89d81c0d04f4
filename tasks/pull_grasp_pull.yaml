# pull_grasp_pull — P→G→P: the paper's introductory example.
#
# A box lies on the right of the table and must end on a different face further out on
# the right. The right palm pulls it to the front-centre, both palms reorient it there,
# and the right palm pulls it to the goal.
#
#   rpo run tasks/pull_grasp_pull.yaml
#
# Samplers: the heuristic. The learned gat_cvae (models of models/wide/) finds no plan in 150 s:
#   - as it is: few of its pulls bring the box into the reorient region (21,089
#     precondition rejections in 120 s);
#   - with the pulls widened (latent_scale: {pull_right: 2}, as in pull_grasp) and the goal
#     pitched instead of rolled (rpy 0, 90, 0): still 23,246 of 23,530 grasp-reorient
#     samples on pulled boxes outside the region;
#   - with the start also moved 3 cm in (xy 0.44, -0.19): 6 grasp-reorients out of 8,430,
#     and none of the final pulls from them feasible.
# The learned pull's subgoals cannot go further than its data's (the oracle's moves of up
# to 12 cm); this start needs about 10 cm towards the centre and a turn.
name: pull_grasp_pull
backend: pybullet
surfaces:
  - {name: table, kind: table}
object:
  shape: {type: cuboid, size: [0.08, 0.10, 0.07]}
  start: {surface: table, xy: [0.45, -0.22], yaw_deg: 40}
goal:
  stable: {surface: table, xy: [0.45, -0.2], yaw_deg: -30, rpy_deg: [90, 0, 0]}
skeleton: [pull_right, grasp_reorient, pull_right]
samplers: {default: heuristic}
planner: {k_max: 10, timeout_s: 300, seed: 0}
