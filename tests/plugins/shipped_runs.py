"""`rpo run` of every shipped task the slow tests check, two at a time.

The runs are subprocesses that each keep one core busy while the test process waits, so the
slow tests that check them share one batch on the machine's two cores (the longest first)
instead of running one after another."""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: (task, backend), longest first (seconds measured on 2 cores: 170, 47, 34, 25, 22, 20).
RUNS = [("pull_grasp_pull", "pybullet"), ("bookshelf", "pybullet"), ("grasp_pull", "sapien"),
        ("pull_grasp", "sapien"), ("pull_grasp", "pybullet"), ("grasp_pull", "pybullet")]


def run_all(out_root: Path, workers: int | None = None, timeout: float = 900) -> dict[tuple[str, str], tuple]:
    """``{(task, backend): (CompletedProcess, out_dir)}`` for every entry of :data:`RUNS`;
    ``workers`` runs at a time (default: ``RPO_SHIPPED_RUN_WORKERS``, else 2)."""
    workers = workers or int(os.environ.get("RPO_SHIPPED_RUN_WORKERS", "2"))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}  # one core each

    def one(item):
        task, backend = item
        out = out_root / f"{task}-{backend}"
        args = [sys.executable, "-m", "rpo_framework.cli", "run", f"tasks/{task}.yaml", "--json", "--out", str(out)]
        if backend != "pybullet":
            args[5:5] = ["--set", f"backend={backend}"]
        r = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=timeout, env=env)
        return item, (r, out)

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return dict(pool.map(one, RUNS))
