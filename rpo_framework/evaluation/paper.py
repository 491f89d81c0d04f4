"""The paper's numbers that ``rpo eval report`` sets beside the measured ones.

Simeonov et al., *A Long Horizon Planning Framework for Manipulating Rigid Pointcloud
Objects* (CoRL 2020):

* :data:`TABLE1`: Table 1 (``tab: multistep-results``), multi-step planning success rate
  with a 5 minute budget, final pose error over the trials and planning time over found
  plans, learned (GAT-CVAE, joint mask) against hand-designed samplers, 200 trials per
  skeleton, +- a 95% confidence interval;
* :data:`NOISY`: appendix table ``tab: multistep-results-noisy``, the learned samplers on
  noise-corrupted clouds (depth camera noise model of Ahn et al. 2019);
* :data:`FAILURES`: appendix table ``tab: baseline-compare-failure``, the percentage of 50
  P->G->P trials in which a failure mode occurred (modes overlap);
* :data:`SAMPLES`: appendix table ``tab: baseline-compare-samples``, mean sampling
  iterations on those 50 trials (all, found plans, failed searches);
* :data:`SINGLE_STEP_CLAIMS`: Figure 4 (``fig: single-step-bar``) and its appendix
  breakdown report bars, not numbers: only the orderings the text states are kept.

The paper's "success rate" of Table 1 and of the noise table is the *planning* success
rate (a plan found within the budget), which ``rpo eval multistep`` reports as "plan
found"; "success" there is measured after execution.
"""

from __future__ import annotations

#: Where each table comes from.
SOURCES = {
    "table1": "Table 1 (tab: multistep-results), 200 problems per skeleton, 5 min budget",
    "noisy": "appendix table tab: multistep-results-noisy (learned samplers, noisy clouds)",
    "failures": "appendix table tab: baseline-compare-failure (50 P→G→P problems)",
    "samples": "appendix table tab: baseline-compare-samples (50 P→G→P problems)",
    "fig4": "Figure 4 (fig: single-step-bar) and appendix Figure fig: single-step-breakdown: bars only, no numbers",
}

#: Table 1: ``(kind, skeleton) -> {success, success_ci, pose_cm, pose_cm_ci, pose_deg,
#: pose_deg_ci, time_s, time_s_ci}`` (percent, cm, deg, s; ``*_ci`` the +- half-widths).
TABLE1 = {
    ("learned", "PG"): dict(success=96.9, success_ci=2.3, pose_cm=0.7, pose_cm_ci=0.5, pose_deg=3.0, pose_deg_ci=1.3,
                            time_s=36.0, time_s_ci=6.9),
    ("learned", "GP"): dict(success=95.9, success_ci=2.8, pose_cm=3.8, pose_cm_ci=0.4, pose_deg=28.2, pose_deg_ci=4.9,
                            time_s=30.5, time_s_ci=7.1),
    ("learned", "PGP"): dict(success=86.9, success_ci=4.8, pose_cm=2.2, pose_cm_ci=0.4, pose_deg=18.9, pose_deg_ci=3.9,
                             time_s=63.7, time_s_ci=10.6),
    ("heuristic", "PG"): dict(success=32.2, success_ci=6.5, pose_cm=0.9, pose_cm_ci=0.4, pose_deg=8.3, pose_deg_ci=5.0,
                              time_s=110.0, time_s_ci=19.8),
    ("heuristic", "GP"): dict(success=70.4, success_ci=6.3, pose_cm=3.2, pose_cm_ci=0.5, pose_deg=18.1, pose_deg_ci=5.2,
                              time_s=65.4, time_s_ci=12.9),
    ("heuristic", "PGP"): dict(success=54.3, success_ci=7.0, pose_cm=2.4, pose_cm_ci=0.8, pose_deg=16.2, pose_deg_ci=6.5,
                               time_s=69.7, time_s_ci=15.1),
}

#: The noise table (learned samplers only), same fields as :data:`TABLE1`.
NOISY = {
    "PG": dict(success=94.5, success_ci=3.3, pose_cm=1.1, pose_cm_ci=0.5, pose_deg=5.8, pose_deg_ci=3.0,
               time_s=30.0, time_s_ci=5.3),
    "GP": dict(success=95.9, success_ci=2.8, pose_cm=3.9, pose_cm_ci=0.5, pose_deg=30.1, pose_deg_ci=5.7,
               time_s=22.8, time_s_ci=5.3),
    "PGP": dict(success=87.9, success_ci=4.5, pose_cm=2.1, pose_cm_ci=0.3, pose_deg=16.6, pose_deg_ci=3.7,
                time_s=55.5, time_s_ci=10.4),
}

#: Failure table, P->G->P: percent of trials in which each mode occurred.
FAILURES = {
    "learned": {"colliding_start": 3.5, "colliding_goal": 13.4, "infeasible_path": 44.2, "precondition": 62.4},
    "heuristic": {"colliding_start": 7.3, "colliding_goal": 38.9, "infeasible_path": 70.5, "precondition": 43.4},
}

#: Samples table, P->G->P: mean sampling iterations (all trials, found plans, failed searches).
SAMPLES = {
    "learned": {"all": 46.5, "found": 37.6, "failed": 137.7},
    "heuristic": {"all": 113.3, "found": 70.7, "failed": 130.1},
}

#: The noise claim of the issue (the paper's numbers stay within 3 points).
NOISE_TOLERANCE_POINTS = 5.0

#: Figure 4's orderings, as the paper's text states them: ``(claim, better, worse, skills,
#: what the paper says)``; ``better`` / ``worse`` are sampler roles (:func:`~rpo_framework.
#: evaluation.report_claims.single_step_role`).
SINGLE_STEP_CLAIMS = [
    ("GAT > PointNet++", "gat_joint_mask", "pointnet", ("grasp_reorient", "push_right"),
     "GAT outperforms PointNet++ on grasping and pushing; similar on pulling (Fig. 4)"),
    ("mask > trans", "gat_joint_mask", "gat_joint_trans", ("grasp_reorient", "push_right"),
     "the mask subgoal (Joint/Indep Mask) beats the predicted transform (Joint Trans): errors, sticking (appendix)"),
    ("joint > indep", "gat_joint_mask", "gat_indep_mask", ("grasp_reorient", "push_right"),
     "joint prediction beats independent prediction (feasible within 15: appendix Fig. 8d)"),
    ("learned > heuristic (single-step)", "gat_joint_mask", "heuristic", ("grasp_reorient", "push_right", "pull_right"),
     "the learned samplers beat the hand-designed one"),
]
