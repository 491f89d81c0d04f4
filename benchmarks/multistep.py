#!/usr/bin/env python
"""Multi-step planning benchmark (the paper's Table 1 protocol at this machine's size).

For each skeleton (P->G, G->P, P->G->P) it draws random novel cuboids with random stable
start poses and goals (see ``rpo_framework.evaluation.problems`` for the ranges), plans
with a planning budget, executes the plan in physics and reports per skeleton: success
rate with a 95% (Wilson) interval, mean final pose error (cm / deg) over successes, mean
planning time over found plans and mean samples. Prints a table and writes a CSV.

    python benchmarks/multistep.py --sampler heuristic --trials 30 --budget-s 60 --workers 2
    python benchmarks/multistep.py --sampler gat_cvae --set latent_scale=3 --trials 30 --csv out.csv
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from rpo_framework.evaluation.problems import SIZE_RANGE, SKELETONS, random_problem
from rpo_framework.evaluation.stats import mean_ci, wilson_interval


def is_flip(problem) -> bool:
    """Whether the goal puts down the face opposite the one the object starts on (a 180
    degree turn, which one grasp-reorient cannot do with this palm on small boxes: see
    ``benchmarks/feasibility_map.py``)."""
    import numpy as np

    from rpo_framework.geometry import rpy_to_matrix

    down = [rpy_to_matrix(np.radians(p["rpy_deg"])).T @ np.array([0.0, 0.0, -1.0])
            for p in (problem.start, problem.goal)]
    return bool(down[0] @ down[1] < -0.9)


def run_trial(args: tuple) -> dict:
    skeleton, seed, sampler, budget_s, backend, settings = args
    from rpo_framework.session import run_task
    from rpo_framework.task import parse_task

    problem = random_problem(skeleton, seed)
    flip = is_flip(problem)
    task = parse_task(problem.task_dict(sampler, budget_s, backend, settings))
    t0 = time.perf_counter()
    try:
        report = run_task(task, seed=seed, video=False)  # nothing is written: no video
    except Exception as exc:  # a crashed trial counts as a failure, with its reason
        return {"skeleton": skeleton, "seed": seed, "flip": flip, "plan_found": False, "success": False,
                "error": repr(exc), "wall_s": time.perf_counter() - t0}
    d = report.as_dict()
    return {"skeleton": skeleton, "seed": seed, "flip": flip, "plan_found": d["plan_found"], "success": d["success"],
            "planning_time_s": d["planning_time_s"], "samples": d["samples"], "pose_error_cm": d["pose_error_cm"],
            "pose_error_deg": d["pose_error_deg"], "failures": d["failures"], "wall_s": time.perf_counter() - t0,
            "error": ""}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sampler", default="heuristic")
    ap.add_argument("--trials", type=int, default=30, help="problems per skeleton")
    ap.add_argument("--budget-s", type=float, default=60.0, help="planning budget per problem (s)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skeletons", default="PG,GP,PGP")
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--seed", type=int, default=1000, help="first problem seed")
    ap.add_argument("--csv", type=Path, default=None, help="CSV of per-trial results (default benchmarks/results/...)")
    ap.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                    help="a setting of the sampler (YAML value), e.g. --set latent_scale=3; repeatable")
    a = ap.parse_args(argv)
    from rpo_framework.errors import RpoError
    from rpo_framework.task import apply_overrides

    try:
        settings = apply_overrides({}, a.settings)  # KEY=VALUE, YAML values
    except RpoError as exc:
        ap.error(str(exc))
    skeletons = [s.strip().upper() for s in a.skeletons.split(",")]
    for s in skeletons:
        if s not in SKELETONS:
            ap.error(f"unknown skeleton {s}; choose from {', '.join(SKELETONS)}")
    jobs = [(s, a.seed + i, a.sampler, a.budget_s, a.backend, settings) for s in skeletons for i in range(a.trials)]
    console = Console()
    console.print(f"{len(jobs)} problems, cuboid sides {SIZE_RANGE[0]}-{SIZE_RANGE[1]} m, sampler {a.sampler} {settings or ''}, "
                  f"budget {a.budget_s} s, {a.workers} workers")
    results = []
    t0 = time.perf_counter()
    with Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TimeRemainingColumn(), console=console) as prog:
        bar = prog.add_task("trials", total=len(jobs))
        if a.workers <= 1:
            for j in jobs:
                results.append(run_trial(j))
                prog.update(bar, advance=1, description=f"trials ({sum(r['success'] for r in results)} ok)")
        else:
            with ProcessPoolExecutor(max_workers=a.workers) as ex:
                for r in ex.map(run_trial, jobs):
                    results.append(r)
                    prog.update(bar, advance=1, description=f"trials ({sum(x['success'] for x in results)} ok)")
    wall = time.perf_counter() - t0
    table = Table(title=f"Multi-step planning, sampler {a.sampler} ({a.trials} problems each, budget {a.budget_s:g} s)")
    for col in ("Skeleton", "Success Rate (%)", "Plan found (%)", "No flip: success", "Flips: success",
                "Pose Error (cm / deg)", "Time (s)", "Samples"):
        table.add_column(col)
    rows = []
    for s in skeletons:
        rs = [r for r in results if r["skeleton"] == s]
        ok = [r for r in rs if r["success"]]
        found = [r for r in rs if r["plan_found"]]
        lo, hi = wilson_interval(len(ok), len(rs))
        rate = 100 * len(ok) / max(len(rs), 1)
        cm, cm_h = mean_ci([r["pose_error_cm"] for r in ok])
        deg, deg_h = mean_ci([r["pose_error_deg"] for r in ok])
        tm, tm_h = mean_ci([r["planning_time_s"] for r in found])
        sm, sm_h = mean_ci([r.get("samples") for r in rs])
        name = "->".join(s)
        plain = [r for r in rs if not r.get("flip")]
        flips = [r for r in rs if r.get("flip")]
        table.add_row(name, f"{rate:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]", f"{100 * len(found) / max(len(rs), 1):.1f}",
                      f"{sum(r['success'] for r in plain)}/{len(plain)}", f"{sum(r['success'] for r in flips)}/{len(flips)}",
                      f"{cm:.1f} ± {cm_h:.1f} / {deg:.1f} ± {deg_h:.1f}", f"{tm:.1f} ± {tm_h:.1f}", f"{sm:.1f} ± {sm_h:.1f}")
        rows.append((name, rate, lo, hi, cm, deg, tm, sm))
    console.print(table)
    errors = [r for r in results if r.get("error")]
    if errors:
        console.print(f"[yellow]{len(errors)} trials raised errors, e.g. {errors[0]['error']}[/]")
    console.print(f"wall time {wall:.0f} s")
    out = a.csv or Path(__file__).parent / "results" / f"multistep-{a.sampler}.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["skeleton", "seed", "flip", "plan_found", "success", "planning_time_s", "samples",
                                          "pose_error_cm", "pose_error_deg", "wall_s", "error"], extrasaction="ignore")
        w.writeheader()
        w.writerows(results)
    console.print(f"per-trial results: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
