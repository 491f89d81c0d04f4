# bookshelf — the paper's multi-surface demo: a book lying on the table ends standing
# upright on an elevated shelf, in five steps.
#
# The book (16 × 12 × 7 cm) lies flat on the table out to the right. The shelf is a
# second surface, a board 10 cm above the table on its left; its own point
# cloud, segmented from the cameras' images, is the registration target of the step that
# places the book on it. The right palm pulls the book, in three moves, to the
# front-centre of the table while it lies flat; both palms stand it up on its long edge;
# both palms lift it onto the shelf, standing. The last subgoal is solved by the planner from
# the goal; the others are sampled from the clouds. Execution re-observes the book before
# every step and replans the rest when it is off the plan.
#
#   rpo run tasks/bookshelf.yaml
name: bookshelf
backend: pybullet
surfaces:
  - {name: table, kind: table}
  - {name: shelf, top: [0.42, 0.26, 0.2], size: [0.16, 0.24, 0.02]}
object:
  shape: {type: cuboid, size: [0.16, 0.12, 0.07]}
  start: {surface: table, xy: [0.44, -0.16], yaw_deg: 80}
  mass: 0.3
goal:
  stable: {surface: shelf, xy: [0.42, 0.26], yaw_deg: 90, rpy_deg: [90, 0, 0]}
skeleton:
  - pull_right
  - pull_right
  - pull_right
  - grasp_reorient
  - {skill: pick_place, target: shelf}
# The book is stood up in a narrower region than the default (x from 0.34 m instead of
# 0.28 m): the planner then finds a plan in about 6 s (1,410 samples) that executes. Not
# every plan does: squeezing the 16 cm book across its length, grasp-reorient loses
# contact on some.
# The learned samplers do not solve this task yet: with gat_cvae for every step (and the
# models of models/wide/) the pulls and the grasp-reorient find samples, but no
# pick-place onto the shelf is feasible from their contacts in 300 s; with gat_cvae for
# the first four steps and the heuristic for the pick-place a plan is found in 4-22 s,
# and its grasp-reorient keeps contact for seed 0 only of seeds 0-2:
#   rpo run tasks/bookshelf.yaml --set samplers.default=gat_cvae \
#     --set 'samplers.per_skill={pick_place: heuristic}' \
#     --set 'samplers.settings={gat_cvae: {checkpoints: {grasp_reorient: wide/joint_mask/grasp_reorient}}}'
preconditions:
  grasp_reorient: [{name: reorient_region, settings: {x_range: [0.34, 0.46]}}]
samplers: {default: heuristic}
planner: {k_max: 10, timeout_s: 300, seed: 0}
