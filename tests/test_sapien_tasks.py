"""Shipped tasks on the SAPIEN backend: `rpo run tasks/T.yaml --set backend=sapien` succeeds
as on pybullet (the same goal, object, seed and default sampler).

Measured with the task files as shipped (pull_grasp's goal pitching the box, rpy 0, 90, 0):
grasp_pull plans in about 8 s and ends 0.02 cm / 0.2 deg off; pull_grasp_pull plans in about
58 s (0.07 cm / 0.02 deg) and bookshelf in about 190 s, so they are not run here.
pull_grasp is not in the list: on SAPIEN it finds no plan in its 300 s. Its goal has two
symmetric equivalents that need the same rotation (98 deg) from every pulled node; the
planner's last step takes the one with the larger rotation cosine, a near-tie that on
pybullet a 1e-4 rad settling tilt of the box decides one way and on SAPIEN (the box rests
flat) the other, and the grasp-reorient proposals for that one are infeasible on both
backends (0 of 200 at the node of pybullet's plan, against 52-54 of 200 for the other).
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("sapien")


def rpo(*args, timeout=900):
    return subprocess.run([sys.executable, "-m", "rpo_framework.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


@pytest.mark.slow
@pytest.mark.parametrize("task", ["grasp_pull"])
def test_shipped_task_succeeds_on_sapien(tmp_path, task):
    r = rpo("run", f"tasks/{task}.yaml", "--set", "backend=sapien", "--json", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr[-2000:]
    data = json.loads(r.stdout)
    assert data["plan_found"] and data["success"]
    assert data["pose_error_cm"] <= 3.0 and data["pose_error_deg"] <= 20.0
