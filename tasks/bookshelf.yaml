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
# 0.28 m), where both arms reach it clear of the shelf.
#
# Samplers: the learned gat_cvae for every step, with the grasp-reorient and pick-place
# models of models/wide/ (trained on cuboids up to 17 cm: the 16 cm book is larger than
# the main datasets' 5-10 cm). Measured on this task (rpo run ... --seed S, two at a time):
#   gat_cvae, seeds 0-4: plans found for all five (12-102 s); 2 of 5 succeed: seed 0
#     (0.86 cm) and seed 1 (its grasp-reorient ends 4.6 cm off, the replan finds a
#     pick-place in 4 s, 1.2 cm). Seed 2's pick-place ends the book 90 deg off; seeds 3 and
#     4 miss the grasp-reorient's subgoal (90 deg / 3.9 cm off) and no pick-place from
#     where the book ends is found in the replan's 60 s.
#   heuristic (--set samplers.default=heuristic), seeds 0-4: 4 of 5 succeed, plans in 2-27 s
#     (seed 4's second pull misses its subgoal by 4.3 cm and the replan finds nothing).
# The task runs seed 1 of the learned sampler: plan in about 20 s, one replan.
preconditions:
  grasp_reorient: [{name: reorient_region, settings: {x_range: [0.34, 0.46]}}]
samplers:
  default: gat_cvae
  settings:
    gat_cvae:
      checkpoints: {grasp_reorient: wide/joint_mask/grasp_reorient, pick_place: wide/joint_mask/pick_place}
planner: {k_max: 10, timeout_s: 300, seed: 1}
