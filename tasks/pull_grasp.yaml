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
# Sampler: the learned gat_cvae for both steps (the shipped models of models/joint_mask/,
# trained on the v3 data: every grasp axis, pulls to any yaw), at the paper's prior N(0, I).
# Until 2026-12-24 the learned grasp-reorient proposed no roll and this task ran the
# heuristic. 10-seed sweep on 2026-12-24 (rpo run tasks/pull_grasp.yaml --seed S, S = 0-9;
# python benchmarks/task_sweep.py tasks/pull_grasp.yaml runs them all, two at a time):
#   2026-12-25 at this version (closed-loop retries, dead ends dropped, the last step but
#   one oversampled; benchmarks/results/task-sweep-2026-12-25-all-v3j): gat_cvae 10 of 10,
#   plans in 4.2 s median (max 5.4), no replan; heuristic 10 of 10, 1.6 s median (max 5.0),
#   one replan.
#   2026-12-25 before the retries (first-hit contact refinement, level palms;
#   benchmarks/results/task-sweep-2026-12-25-three-v3f*): gat_cvae 10 of 10, plans in 3.5 s
#   median (max 5.2); heuristic 10 of 10, 1.4 s median (max 4.0), one replan.
#   On 2026-12-24:
#   gat_cvae: 10 of 10 succeed, plans in 4.3 s median (max 5.3), final errors <= 1.2 cm, no
#     replan (re-swept after the learned sampler gained the unseen support face, face-only
#     palm alignment and antipodal squeezes; before them, 10 of 10 in 3.3 s median).
#   heuristic (--set samplers.default=heuristic): 10 of 10, plans in 2.0 s median (max 4.1).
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
samplers: {default: gat_cvae}
planner: {k_max: 10, timeout_s: 300, seed: 0}
