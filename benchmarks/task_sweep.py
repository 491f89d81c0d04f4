#!/usr/bin/env python
"""Seed sweep of shipped tasks: ``rpo run TASK --seed S`` for every task, sampler and seed.

Each run is its own ``rpo run ... --json --no-video`` process (exactly what a user types,
with ``--set samplers.default=SAMPLER``), ``--workers`` at a time. Printed per task and
sampler: runs that succeed after execution (the task's goal tolerance), plans found,
replans, median and largest planning time, and the final pose errors; each run's JSON
report is written to ``--out``/<task>-<sampler>-<seed>.json and a CSV of all rows to
``--out``/sweep.csv. The exit status is 0 whatever the results.

    python benchmarks/task_sweep.py                         # every task in tasks/, seeds 0-9, both samplers
    python benchmarks/task_sweep.py tasks/pull_grasp.yaml --seeds 0-4 --samplers gat_cvae
    python benchmarks/task_sweep.py --summarise runs/sweep-a runs/sweep-b   # tables of earlier sweeps
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def seed_range(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def report_row(task: str, sampler: str, seed: int, report: dict, wall_s: float | None = None) -> dict:
    from rpo_framework.session import replan_count

    return {"task": task, "sampler": sampler, "seed": seed, "wall_s": wall_s, "plan_found": report["plan_found"],
            "success": report["success"], "planning_time_s": report["planning_time_s"], "samples": report["samples"],
            "replans": replan_count(report["replans"]), "pose_error_cm": report["pose_error_cm"],
            "pose_error_deg": report["pose_error_deg"]}


def rows_from(folder: Path) -> list[dict]:
    """The rows of an earlier sweep, from its reports ``<task>-<sampler>-<seed>.json``."""
    rows = []
    for path in sorted(folder.glob("*-*-*.json")):
        task, sampler, seed = path.stem.rsplit("-", 2)
        rows.append(report_row(task, sampler, int(seed), json.loads(path.read_text()), None))
    return rows


def one_run(task: Path, sampler: str, seed: int, out: Path, timeout_s: float) -> dict:
    cmd = [sys.executable, "-m", "rpo_framework.cli", "run", str(task), "--seed", str(seed), "--json", "--no-video",
           "--set", f"samplers.default={sampler}", "--out", str(out / f"{task.stem}-{sampler}-{seed}")]
    t0 = time.perf_counter()
    row = {"task": task.stem, "sampler": sampler, "seed": seed}
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {**row, "error": f"timed out after {timeout_s:.0f} s", "wall_s": round(time.perf_counter() - t0, 1)}
    wall_s = round(time.perf_counter() - t0, 1)
    try:
        report = json.loads(proc.stdout)
    except json.JSONDecodeError:
        tail = proc.stderr.strip().splitlines()[-1:] or ["no output"]
        return {**row, "error": f"exit {proc.returncode}: {tail[0][:200]}", "wall_s": wall_s}
    (out / f"{task.stem}-{sampler}-{seed}.json").write_text(json.dumps(report, indent=2))
    return report_row(task.stem, sampler, seed, report, wall_s)


def summarise(rows: list[dict]) -> list[str]:
    lines = ["| task | sampler | success | plan found | replans | planning s (median / max) | final error cm / deg (max of successes) | failed seeds |",
             "|---|---|---|---|---|---|---|---|"]
    keys = sorted({(r["task"], r["sampler"]) for r in rows})
    for task, sampler in keys:
        rs = sorted((r for r in rows if r["task"] == task and r["sampler"] == sampler), key=lambda r: r["seed"])
        ok = [r for r in rs if r.get("success")]
        times = [r["planning_time_s"] for r in rs if r.get("planning_time_s") is not None]
        errs = (f"{max(r['pose_error_cm'] or 0 for r in ok):.2f} / {max(r['pose_error_deg'] or 0 for r in ok):.1f}"
                if ok else "-")
        tstr = f"{statistics.median(times):.1f} / {max(times):.1f}" if times else "-"
        failed = ",".join(str(r["seed"]) + ("(" + r["error"] + ")" if "error" in r else "") for r in rs if not r.get("success"))
        lines.append(f"| {task} | {sampler} | {len(ok)}/{len(rs)} | {sum(bool(r.get('plan_found')) for r in rs)}/{len(rs)} "
                     f"| {sum(r.get('replans') or 0 for r in rs)} | {tstr} | {errs} | {failed or '-'} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tasks", nargs="*", type=Path, help="task files (default: tasks/*.yaml)")
    ap.add_argument("--seeds", default="0-9", help="planner seeds, e.g. 0-9 or 0,3,5-7 (default 0-9)")
    ap.add_argument("--samplers", default="gat_cvae,heuristic", help="comma-separated (default gat_cvae,heuristic)")
    ap.add_argument("--workers", type=int, default=2, help="runs at a time (default 2)")
    ap.add_argument("--timeout-s", type=float, default=900, help="per run, wall clock (default 900)")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default runs/sweep-<time>/)")
    ap.add_argument("--summarise", type=Path, nargs="+", metavar="FOLDER",
                    help="run nothing: print the table of earlier sweeps' folders (their JSON reports)")
    args = ap.parse_args(argv)
    if args.summarise:
        print("\n".join(summarise([r for f in args.summarise for r in rows_from(f)])))
        return 0
    tasks = args.tasks or sorted((ROOT / "tasks").glob("*.yaml"))
    out = args.out or ROOT / "runs" / time.strftime("sweep-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(t.resolve(), s, seed) for t in tasks for s in args.samplers.split(",") for seed in seed_range(args.seeds)]
    rows: list[dict] = []
    t0 = time.perf_counter()
    with cf.ThreadPoolExecutor(max_workers=args.workers) as pool:
        futures = [pool.submit(one_run, t, s, seed, out, args.timeout_s) for t, s, seed in jobs]
        for i, fut in enumerate(cf.as_completed(futures), 1):
            r = fut.result()
            rows.append(r)
            state = r.get("error") or ("success" if r.get("success") else "plan found, failed" if r.get("plan_found") else "no plan")
            print(f"[{i}/{len(jobs)}] {r['task']} {r['sampler']} seed {r['seed']}: {state} ({r['wall_s']} s)", flush=True)
    fields = ["task", "sampler", "seed", "success", "plan_found", "planning_time_s", "samples", "replans",
              "pose_error_cm", "pose_error_deg", "wall_s", "error"]
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in sorted(rows, key=lambda r: (r["task"], r["sampler"], r["seed"])):
            w.writerow({k: r.get(k) for k in fields})
    lines = summarise(rows)
    lines.append(f"\n{len(jobs)} runs in {time.perf_counter() - t0:.0f} s on {args.workers} workers; files in {out}")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
