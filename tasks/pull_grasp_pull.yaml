# pull_grasp_pull — P→G→P: the paper's introductory example.
#
# A box lies on the right of the table and must end on a different face further out on
# the right. The right palm pulls it to the front-centre, both palms reorient it there,
# and the right palm pulls it to the goal.
#
#   rpo run tasks/pull_grasp_pull.yaml
#
# The goal rolls the box sideways (rpy 90, 0, 0), as this task did first; from 2026-12-14
# to 2026-12-24 it pitched (rpy 0, 90, 0) because the learned grasp-reorient of the time
# proposed no roll, and its pulls drew latents from N(0, 3² I).
#
# Samplers: the learned gat_cvae for every step (the shipped models of models/joint_mask/,
# trained on the v3 data), at the paper's prior N(0, I). 10-seed sweep on 2026-12-24
# (rpo run tasks/pull_grasp_pull.yaml --seed S, S = 0-9; python benchmarks/task_sweep.py
# tasks/pull_grasp_pull.yaml runs them all, two at a time):
#   2026-12-25 at this version (closed-loop retries, dead ends dropped, the last step but
#   one oversampled; benchmarks/results/task-sweep-2026-12-25-all-v3j): gat_cvae 10 of 10,
#   plans in 4.3 s median (max 5.0), one replan; heuristic 10 of 10, 1.9 s median (max 8.2),
#   three replans.
#   2026-12-25 before the retries (first-hit contact refinement, level palms;
#   benchmarks/results/task-sweep-2026-12-25-three-v3f*): gat_cvae 10 of 10, plans in 4.7 s
#   median (max 7.2), one replan; heuristic 10 of 10, 3.0 s median (max 9.9), five replans.
#   On 2026-12-24:
#   gat_cvae: 10 of 10 succeed, plans in 6.4 s median (max 7.6), final errors <= 0.8 cm /
#     10 deg, one replan (re-swept after the learned sampler gained the unseen support face,
#     face-only palm alignment and antipodal squeezes; before them, 10 of 10 in 3.9 s
#     median).
#   heuristic (--set samplers.default=heuristic): 9 of 10, plans in 5.2 s median (max 19.1).
#     Seed 4: the grasp-reorient lost contact (7.7 cm / 91 deg off) and the replan found no
#     way back.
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
samplers: {default: gat_cvae}
planner: {k_max: 10, timeout_s: 300, seed: 0}
