#!/usr/bin/env python
"""Planning from a saved cloud (``rpo run TASK --cloud FILE``), measured.

For each kind of cloud it saves a simulated observation of the task's object at its start
(``rpo_framework.cloud.save_observed_cloud``, as ``examples/save_cloud.py`` does):

* ``clean``: depth noise off;
* ``noisy``: the task schema's depth-noise model on (``perception.noise.enabled``, its
  default parameters), noise seed 0;
* ``dropped``: noise off, 30 % of the points removed at random;

then, per planner seed, plans for the object the cloud shows and executes the plan in the
simulator with the task's true object (``run_cloud_task``), exactly what ``rpo run TASK
--cloud FILE --seed S`` does. ``--baseline`` also runs the ordinary pipeline (the planner
observes the simulated object itself) with the same perception settings, for comparison.
Prints a table and writes a CSV.

    python benchmarks/cloud.py --seeds 0 1 2 3 4 --baseline --csv benchmarks/results/cloud-pull_grasp.csv
    python benchmarks/cloud.py --seeds 0 1 2 3 4 --set execution.replan=false   # the plan open loop
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rich.console import Console
from rich.table import Table

KINDS = {
    "clean": {"overrides": [], "drop": 0.0},
    "noisy": {"overrides": ["perception.noise.enabled=true"], "drop": 0.0},
    "dropped": {"overrides": [], "drop": 0.3},
}


def row(kind: str, mode: str, seed: int, report, wall_s: float, points: int | None, settings: list[str]) -> dict:
    from rpo_framework.session import replan_count

    d = report.as_dict()
    cloud = d.get("cloud") or {}
    return {"cloud": kind, "mode": mode, "settings": " ".join(settings), "seed": seed, "points": points, "plan_found": d["plan_found"],
            "success": d["success"], "planning_time_s": d["planning_time_s"], "samples": d["samples"],
            "error_cm": d["pose_error_cm"], "error_deg": d["pose_error_deg"], "replans": replan_count(d["replans"]),
            "frame_vs_true_cm": (cloud.get("pose_vs_true_object") or {}).get("cm"),
            "hull_extents": cloud.get("hull_extents"), "wall_s": round(wall_s, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="tasks/pull_grasp.yaml")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--clouds", nargs="+", default=list(KINDS), choices=list(KINDS))
    ap.add_argument("--baseline", action="store_true", help="also run the ordinary pipeline (simulated observation)")
    ap.add_argument("--set", dest="set_", action="append", default=[], metavar="KEY=VALUE",
                    help="task override for every run (repeatable), e.g. execution.replan=false")
    ap.add_argument("--csv", type=Path, default=None)
    args = ap.parse_args(argv)

    from rpo_framework.cloud import load_cloud_object, run_cloud_task, save_observed_cloud
    from rpo_framework.registry import get_registry
    from rpo_framework.session import run_task
    from rpo_framework.task import load_task

    console = Console()
    reg = get_registry()
    task = load_task(args.task, args.set_, registry=reg)
    rows = []
    with tempfile.TemporaryDirectory(prefix="rpo_cloud_bench_") as tmp:
        for kind in args.clouds:
            spec = KINDS[kind]
            seen = load_task(args.task, [*args.set_, *spec["overrides"]], registry=reg)
            path = Path(tmp) / f"{kind}.ply"
            info = save_observed_cloud(seen, path, reg, seed=0, drop=spec["drop"])
            cloud = load_cloud_object(task, path)
            for seed in args.seeds:
                t0 = time.perf_counter()
                rep = run_cloud_task(task, reg, seed=seed, execute=True, cloud=cloud)
                rows.append(row(kind, "cloud", seed, rep, time.perf_counter() - t0, info["points"], args.set_))
                console.print(rows[-1])
                if args.baseline and kind != "dropped":
                    t0 = time.perf_counter()
                    rep = run_task(seen, reg, seed=seed, execute=True)
                    rows.append(row(kind, "simulated", seed, rep, time.perf_counter() - t0, None, args.set_))
                    console.print(rows[-1])
    table = Table(title=f"{task.name}: plan from a saved cloud, execute with the true object")
    for col in ("cloud", "mode", "seed", "points", "plan", "success", "plan s", "error cm / deg", "replans"):
        table.add_column(col)
    for r in rows:
        err = "-" if r["error_cm"] is None else f"{r['error_cm']:.2f} / {r['error_deg']:.1f}"
        table.add_row(r["cloud"], r["mode"], str(r["seed"]), str(r["points"] or "-"), str(r["plan_found"]),
                      str(r["success"]), f"{r['planning_time_s'] or 0:.1f}", err, str(r["replans"]))
    console.print(table)
    for kind in args.clouds:
        for mode in ("cloud", "simulated"):
            sel = [r for r in rows if r["cloud"] == kind and r["mode"] == mode]
            if sel:
                console.print(f"{kind} / {mode}: {sum(r['success'] for r in sel)} of {len(sel)} succeed")
    if args.csv:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
