# bookshelf — the paper's multi-surface demo: a book lying on the table ends standing
# upright on an elevated shelf, in five steps.
#
# The book (16 × 12 × 7 cm) lies flat on the table out to the right. The shelf is a
# second surface, a board 10 cm above the table on its left; its own point
# cloud, segmented from the cameras' images, is the registration target of the step that
# places the book on it. The right palm pulls the book, in three moves, to the
# front-centre of the table while it lies flat; both palms stand it up on its long edge;
# both palms lift it onto the shelf, standing. The last subgoal is solved by the planner from
# the goal; the others are sampled from the clouds. Execution re-observes the book after
# every step, replans the rest when it is off the plan and tries a step again when the
# cameras see that it missed.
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
# Samplers: the learned gat_cvae for every step at the paper's prior, with the v3 models of
# models/joint_mask/ (cuboids up to 17 cm). 10-seed sweep (rpo run tasks/bookshelf.yaml
# --seed S, S = 0-9; python benchmarks/task_sweep.py tasks/bookshelf.yaml runs them all, two
# at a time):
#   gat_cvae, 2026-12-25 at this version (dead ends dropped and the last step but one
#     oversampled, 7934f62; benchmarks/results/task-sweep-2026-12-25-all-v3j): 8 of 10 again,
#     the same seeds 3 and 4 failing the same way (the planner changes touch only the last
#     two steps' search here), plans found for all ten (16.8 s median, max 67 s), 15
#     replans; heuristic 3 of 10 (seeds 0, 2, 7), 7.8 s median, 20 replans.
#   gat_cvae, 2026-12-25 with closed-loop retries (a look after every step; a step seen to
#     have missed is tried again when the rest cannot mend it, or after the last step;
#     0ebed98): 8 of 10 succeed (all but seeds 3 and 4: a pull 41 deg off its yaw, then a
#     grasp-reorient that dropped the book and no plan from where it lay; a grasp-reorient
#     4.5 cm off, then two pick-places onto the shelf 7.5 and 17 cm off), plans found for all
#     ten (15 s median, max 56 s), 15 replans in all, of which seed 1's retry of the
#     pick-place saved it (benchmarks/results/task-sweep-2026-12-25-bookshelf-v3h).
#   heuristic, the same day and version: 3 of 10 (seeds 0, 2, 7), plans found for all ten
#     (7 s median), 20 replans.
#   gat_cvae, 2026-12-25 before the retries (first-hit contact refinement, level palms): 7 of
#     10 succeed (all but seeds 1, 3, 4: a pick-place onto the shelf dropped the book; a
#     pull 41 deg off its yaw, then a grasp-reorient that lost the book; a grasp-reorient
#     that set it down 4.5 cm off), plans found for all ten (21 s median, max 81 s), 12
#     replans in all (benchmarks/results/task-sweep-2026-12-25-bookshelf-v3f).
#   heuristic, 2026-12-25 at this version: 3 of 10 (seeds 7 and 9 succeed), plans found for
#     all ten (9 s median) (benchmarks/results/task-sweep-2026-12-25-bookshelf-v3f-heuristic).
#   gat_cvae, 2026-12-25 with the contact refinement before: 8 of 10 succeed (all
#     but seeds 0 and 6; the book ends 2.3 and 3.8 cm / 90 deg off its goal), plans found for
#     all ten (12 s median, max 29 s), final errors <= 2.2 cm / 0.4 deg, 11 replans in all
#     (benchmarks/results/task-sweep-2026-12-25-bookshelf-v3d-nofaces; with
#     refine_on_faces on, 5 of 10).
#   gat_cvae, 2026-12-24: 7 of 10 succeed (all but seeds 0, 4, 6), plans found for all ten (17 s median,
#     max 41 s), final errors <= 1.7 cm / 2 deg, 12 replans in all (re-swept after the
#     learned sampler gained the unseen support face, face-only palm alignment and
#     antipodal squeezes; before them also 7 of 10, seeds 0, 4, 9 failing). Seed 0: two
#     pulls of the 16 cm book left it 27 and 31 deg off its yaw, and the pick-place onto the
#     shelf ended 9.9 cm / 39 deg off; seed 4: after a pull 4.5 cm off, the pick-place ended
#     off the shelf (49 cm / 91 deg, contact kept); seed 6: the grasp-reorient set the book
#     down 3.2 cm off and the replan found no pick-place within 60 s. (With the first-round pick-place model of models/wide/ and the last
#     step's palms as predicted: 4 of 10, four of the failures in the pick-place.)
#   heuristic (--set samplers.default=heuristic), 2026-12-24: 4 of 10 (seeds 1, 4, 5, 8), plans in 9 s
#     median; its pulls of the 16 cm book miss their yaw by 33-108 deg and its pick-places
#     drop the book.
# This is below the 9 of 10 the learned-sampler issue asks for; what is left is the
# executions: pulls of the 16 cm book that miss its yaw, grasp-reorients and pick-places
# that let the book slide or drop. Sweeps of the same code spread by 2-3 of 10 (8, 7, 5 of
# 10 at three nearby versions).
# The task runs the default planner seed, 0.
preconditions:
  grasp_reorient: [{name: reorient_region, settings: {x_range: [0.34, 0.46]}}]
samplers:
  default: gat_cvae
planner: {k_max: 10, timeout_s: 300, seed: 0}
