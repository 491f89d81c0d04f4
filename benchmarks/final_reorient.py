#!/usr/bin/env python
"""The last step of P->G alone: one grasp-reorient to a fixed goal, planned and executed.

For every seed the start is that of the G->P benchmark problem (a face down in the reorient
region) and the goal that of the P->G problem (another face down, a new yaw and position),
so the planner's only step has a fixed subgoal and the sampler chooses only the palms. Each
sampler plans it (``--budget-s``) and executes the plan in pybullet. One JSON line per run
goes to ``--out``: plan found, success, samples, planning time, the execution's contact and
error, and the planned grasp's geometry (the angle between the palms' centre line and the
subgoal's rotation axis, how far the centroid is from that line, the palms' spread). The
summary per sampler is printed at the end.

    python benchmarks/final_reorient.py --samplers gat_cvae,heuristic --seeds 1000-1039 --out /tmp/final.jsonl
    python benchmarks/final_reorient.py --samplers gat_cvae --set fixed_subgoal_clear_palms=false ...
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

import numpy as np
import yaml
from scipy.spatial.transform import Rotation


def grasp_geometry(step) -> dict[str, float]:
    T_o = np.asarray(step.params.T_o, float)
    c = step.cloud_before.points.mean(axis=0)
    pl, pr = (np.asarray(step.params.T_pc[a], float)[:3, 3] for a in ("left", "right"))
    line = (pl - pr) / np.linalg.norm(pl - pr)
    rv = Rotation.from_matrix(T_o[:3, :3]).as_rotvec()
    axis = rv / max(np.linalg.norm(rv), 1e-9)
    d = c - pr
    return {"turn_deg": float(np.degrees(np.linalg.norm(rv))),
            "axis_vs_line_deg": float(np.degrees(np.arccos(min(1.0, abs(float(line @ axis)))))),
            "com_off_cm": float(100 * np.linalg.norm(d - (d @ line) * line)),
            "width_cm": float(100 * np.linalg.norm(pl - pr))}


def run_one(sampler: str, seed: int, budget_s: float, settings: dict) -> dict | None:
    import rpo
    from rpo_framework.evaluation.problems import random_problem
    from rpo_framework.task import parse_task

    start, goal = random_problem("GP", seed), random_problem("PG", seed)
    if start.start["rpy_deg"] == goal.goal["rpy_deg"]:
        return None  # the same face down: nothing to reorient
    raw = start.task_dict(sampler, budget_s, sampler_settings=settings or None)
    raw.update(goal={"stable": goal.goal}, skeleton=["grasp_reorient"], execution={"video": False})
    report = rpo.run(parse_task(raw), seed=seed)
    row = {"sampler": sampler, "seed": seed, "found": bool(report.plan.found), "success": bool(report.success),
           "samples": report.plan.stats.samples, "planning_s": round(report.plan.stats.planning_time_s, 3),
           "size": start.size}
    if report.plan.found:
        row.update(grasp_geometry(report.plan.steps[0]))
    if report.executed:
        r = report.executed[0].result
        row.update(contact_kept=bool(r.contact_kept), error_cm=r.error_cm, error_deg=r.error_deg, reason=r.reason)
    return row


def summarise(rows: list[dict]) -> None:
    for sampler in dict.fromkeys(r["sampler"] for r in rows):
        R = [r for r in rows if r["sampler"] == sampler]
        found = [r for r in R if r["found"]]
        samples = [r["samples"] for r in found] or [0]
        print(f"{sampler:12s} runs {len(R):3d}  found {len(found):3d}  succeeded {sum(r['success'] for r in R):3d}  "
              f"contact lost {sum(not r.get('contact_kept', True) for r in found):2d}  samples per found plan "
              f"mean {statistics.mean(samples):.0f} median {statistics.median(samples):.0f}  "
              f"planning median {statistics.median(r['planning_s'] for r in R):.1f} s")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samplers", default="gat_cvae,heuristic")
    ap.add_argument("--seeds", default="1000-1039", help="FIRST-LAST")
    ap.add_argument("--budget-s", type=float, default=60.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="sampler setting (YAML value), for every sampler given; repeatable")
    ap.add_argument("--out", required=True, help="JSON lines file (appended to)")
    a = ap.parse_args(argv)
    first, last = (int(v) for v in a.seeds.split("-"))
    settings = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in a.set)}
    rows = []
    with open(a.out, "a") as out:
        for seed in range(first, last + 1):
            for sampler in a.samplers.split(","):
                row = run_one(sampler, seed, a.budget_s, settings)
                if row is None:
                    continue
                rows.append(row)
                print(json.dumps(row), file=out, flush=True)
                print(f"{sampler} seed {seed}: found {row['found']} success {row['success']} samples {row['samples']}",
                      file=sys.stderr, flush=True)
    summarise(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
