#!/usr/bin/env python
"""Multi-step planning benchmark (the paper's Table 1 protocol at this machine's size).

A thin caller of ``rpo eval multistep`` (``rpo_framework.evaluation.multistep``), kept
with its original flags. For each skeleton (P->G, G->P, P->G->P) it draws random novel
cuboids with random stable start poses and goals (see ``rpo_framework.evaluation.
problems`` for the ranges), plans every problem with each sampler within the budget,
executes the plan in physics and reports per skeleton and sampler: success after
execution and plan found with 95% (Wilson) intervals, planning time, samples, failures
by mode; problems that ask for the opposite face are counted apart. Prints the tables,
writes the run folder (``--out``, default ``runs/multistep-<time>/``) and a copy of the
per-trial CSV (``--csv``).

    python benchmarks/multistep.py --sampler heuristic --trials 30 --budget-s 60 --workers 2
    python benchmarks/multistep.py --sampler gat_cvae,heuristic --set gat_cvae.latent_scale=3 --trials 30 --csv out.csv
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rpo_framework.evaluation.problems import is_flip  # noqa: E402,F401  (kept importable from here)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sampler", default="heuristic", help="sampler plugin(s), comma-separated: same problems for each")
    ap.add_argument("--trials", type=int, default=30, help="problems per skeleton")
    ap.add_argument("--budget-s", type=float, default=60.0, help="planning budget per problem (s)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skeletons", default="PG,GP,PGP")
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--seed", type=int, default=1000, help="first problem seed")
    ap.add_argument("--csv", type=Path, default=None,
                    help="copy of the per-trial CSV (default benchmarks/results/multistep-<samplers>.csv)")
    ap.add_argument("--out", type=Path, default=None, help="run folder (default runs/multistep-<time>/)")
    ap.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                    help="a sampler setting (YAML value), e.g. --set latent_scale=3, or SAMPLER.KEY=VALUE; repeatable")
    a = ap.parse_args(argv)
    from rich.console import Console

    from rpo_framework.errors import RpoError
    from rpo_framework.evaluation.multistep import command_line, multistep_command
    from rpo_framework.evaluation.multistep_summary import summary_tables

    console = Console()
    names = [s.strip() for s in a.sampler.split(",") if s.strip()]
    csv_path = a.csv or Path(__file__).parent / "results" / f"multistep-{'-'.join(names)}.csv"
    try:
        summary = multistep_command(skeletons=[a.skeletons], samplers=[a.sampler], overrides=a.settings,
                                    trials=a.trials, seed=a.seed, budget_s=a.budget_s, workers=a.workers,
                                    backend=a.backend, out_dir=a.out, extra_csv=csv_path, console=console,
                                    command=command_line(argv, prog="python benchmarks/multistep.py"))
    except RpoError as exc:
        ap.exit(2, f"error: {exc}\n")
    for table in summary_tables(summary["rows"], a.budget_s):
        console.print(table)
    if summary["crashed_example"]:
        console.print(f"[yellow]{sum(r['crashed'] for r in summary['rows'])} trials raised errors, "
                      f"e.g. {summary['crashed_example']}[/]")
    console.print(f"wall time {summary['wall_s']:.0f} s")
    console.print(f"per-trial results: {csv_path} (run folder {Path(summary['files']['summary_json']).parent})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
