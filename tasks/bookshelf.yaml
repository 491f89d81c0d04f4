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
# the main datasets' 5-10 cm). Measured on this task on 2026-12-20 (rpo run ... --seed S
# --no-video, two runs at a time):
#   gat_cvae, seeds 0-4: plans found for all five (9-78 s); 4 of 5 succeed, final errors
#     0.2-1.7 cm. Seed 0's grasp-reorient ends 3.4 cm / 90 deg off its subgoal and the
#     replan finds a pick-place from there in 4 s (1.2 cm); seed 4's ends 2.6 cm / 90 deg
#     off and the replan finds none in 60 s.
#   heuristic (--set samplers.default=heuristic), seeds 0-4: plans found for all five
#     (10-64 s); 2 of 5 succeed (seeds 1 and 4). Its pulls of the 16 cm book miss their
#     subgoals by up to 5.4 cm or 96 deg (pulls now reach any yaw), and the replans end the
#     book 53-94 deg off (it was 4 of 5 on 2026-12-17, with pulls of at most 60 deg).
# The task runs the default planner seed, 0.
preconditions:
  grasp_reorient: [{name: reorient_region, settings: {x_range: [0.34, 0.46]}}]
samplers:
  default: gat_cvae
  settings:
    gat_cvae:
      checkpoints: {pick_place: wide/joint_mask/pick_place}
planner: {k_max: 10, timeout_s: 300, seed: 0}
