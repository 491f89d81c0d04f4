# grasp_pull — G→P: reorient a box in place, then pull it to a goal out to the right.
#
# The box starts in the reorientation region at the front-centre of the table. Both palms
# grasp it and put it down on another face; the right palm then pulls it to the goal,
# which neither palm could reach while reorienting.
#
#   rpo run tasks/grasp_pull.yaml
#
# Samplers: the learned gat_cvae for both steps (the shipped models of models/joint_mask/,
# trained on the v3 data), at the paper's prior N(0, I). 10-seed sweep on 2026-12-24
# (rpo run tasks/grasp_pull.yaml --seed S, S = 0-9; python benchmarks/task_sweep.py
# tasks/grasp_pull.yaml runs them all, two at a time):
#   2026-12-25 at this version (closed-loop retries, dead ends dropped, the last step but
#   one oversampled; benchmarks/results/task-sweep-2026-12-25-all-v3j): gat_cvae 10 of 10,
#   plans in 4.5 s median (max 5.2), no replan; heuristic 10 of 10, 1.8 s median (max 2.7),
#   three replans.
#   2026-12-25 before the retries (first-hit contact refinement, level palms;
#   benchmarks/results/task-sweep-2026-12-25-three-v3f*): gat_cvae 9 of 10 (seed 7: the
#   grasp-reorient set the box down 90 deg off), plans in 3.7 s median (max 5.2);
#   heuristic 8 of 10 (seeds 3 and 6), 1.2 s median (max 4.4).
#   On 2026-12-24:
#   gat_cvae: 10 of 10 succeed, plans in 3.6 s median (max 5.1), final errors <= 0.5 cm /
#     4 deg, one replan (re-swept after the learned sampler gained the unseen support face,
#     face-only palm alignment and antipodal squeezes; before them 9 of 10: seed 2's
#     grasp-reorient lost contact).
#   heuristic (--set samplers.default=heuristic): 8 of 10, plans in 1.7 s median (max 5.6).
#     Seeds 3 and 8: the grasp-reorient ended 90 deg off and the pull lost the box.
# (Before the v3 models: gat_cvae 6 of 6 and heuristic 4 of 6 over seeds 0-5. Settling the
# registered subgoals flat, settle_subgoals, took gat_cvae from 3 of 6 to 6 of 6 then.)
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
