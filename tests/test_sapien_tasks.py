"""Shipped tasks on the SAPIEN backend: `rpo run tasks/T.yaml --set backend=sapien` succeeds
as on pybullet (the same goal, object, seed and default sampler).

pull_grasp (planned in about 5 s on SAPIEN) and grasp_pull (about 8 s) run here, in the
batch of shipped-task runs that ``tests/plugins/shipped_runs.py`` makes two at a time;
pull_grasp_pull (about 70 s) and bookshelf (a few minutes) are left to the closing
measurements to keep the suite within its time. pull_grasp used to find no plan on SAPIEN:
its goal has two symmetric equivalents that need the same rotation from every pulled node,
a near-tie that a 1e-4 rad settling tilt decided differently per backend, and only one of
them is reachable; the planner now draws among such ties (``planner.GOAL_TIE_DEG``).
"""

import json

import pytest


@pytest.mark.slow
@pytest.mark.parametrize("task", ["pull_grasp", "grasp_pull"])
def test_shipped_task_succeeds_on_sapien(shipped_runs, task):
    r, _ = shipped_runs[(task, "sapien")]  # rpo run tasks/TASK.yaml --set backend=sapien --json
    assert r.returncode == 0, r.stderr[-2000:]
    data = json.loads(r.stdout)
    assert data["plan_found"] and data["success"]
    assert data["pose_error_cm"] <= 3.0 and data["pose_error_deg"] <= 20.0
