"""`rpo run` / `rpo plan`: bad input gives one message and exit 2; shipped tasks succeed."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]


def rpo(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "rpo_framework.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def task_file(tmp_path, **changes):
    data = yaml.safe_load((ROOT / "tasks" / "grasp_pull.yaml").read_text())
    for k, v in changes.items():
        node = data
        keys = k.split(".")
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = v
    p = tmp_path / "task.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize("command", ["run", "plan"])
@pytest.mark.parametrize("case,changes,expected", [
    ("malformed", {"object.shape.size": [0.1, 0.1]}, "object.shape.size: expected 3 positive numbers"),
    ("unknown_plugin", {"samplers.default": "clairvoyant"}, "samplers.default: unknown sampler 'clairvoyant'"),
    ("missing_mesh", {"object.shape": {"type": "mesh", "file": "no/such/mesh.obj"}}, "mesh file not found"),
    ("goal_off_surfaces", {"goal": {"pose": {"position": [2.0, 2.0, 0.2]}}}, "off every surface"),
])
def test_bad_input_exit_2_without_traceback(tmp_path, command, case, changes, expected):
    r = rpo(command, str(task_file(tmp_path, **changes)), "--json")
    assert r.returncode == 2, r.stderr
    assert expected in r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""


def test_unknown_task_file():
    r = rpo("run", "tasks/nope.yaml")
    assert r.returncode == 2 and "task file not found" in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("task", ["grasp_pull", "pull_grasp", "pull_grasp_pull", "bookshelf"])
def test_shipped_task_runs_and_reports(shipped_runs, task):
    """Every shipped task plans and executes its whole skeleton at seed 0 and reports the
    outcome in its exit status. The three tasks whose 10-seed sweeps succeed for at least 9
    seeds must succeed; the bookshelf (7 of 10 on 2026-12-24, failing at seed 0, see its comment) must only
    report what happened, with the exit status to match."""
    r, out = shipped_runs[(task, "pybullet")]  # rpo run tasks/TASK.yaml --json --out OUT
    data = json.loads(r.stdout)
    assert r.returncode == (0 if data["success"] else 1), r.stderr[-2000:]
    assert data["plan_found"]
    if task != "bookshelf":
        assert data["success"], data["executed"]
        assert data["pose_error_cm"] <= 3.0 and data["pose_error_deg"] <= 20.0
    else:
        assert data["success"] == (data["pose_error_cm"] <= 3.0 and data["pose_error_deg"] <= 20.0)
    assert {"task", "seed", "planning_time_s", "samples", "failures", "steps"} <= set(data)
    skeleton = [s if isinstance(s, str) else s["skill"]
                for s in yaml.safe_load((ROOT / "tasks" / f"{task}.yaml").read_text())["skeleton"]]
    assert [s["skill"] for s in data["steps"]] == skeleton
    files = {p.name for p in out.iterdir()}
    assert {"plan.json", "stats.json", "scene_0_before.png"} <= files
    assert sum(f.startswith("plan_") and f.endswith(".png") for f in files) == len(skeleton)
    assert sum(f.startswith("scene_") for f in files) == len(skeleton) + 1


def test_failed_run_exits_1(tmp_path):
    """No plan within the budget: a report, no traceback, and exit status 1 (not 0)."""
    r = rpo("run", "tasks/grasp_pull.yaml", "--json", "--set", "planner.timeout_s=0.001", "--out", str(tmp_path / "o"))
    assert r.returncode == 1, r.stderr[-2000:]
    assert json.loads(r.stdout)["success"] is False
    assert "Traceback" not in r.stderr


def test_a_goal_the_only_skill_cannot_reach_says_why_at_once(tmp_path):
    """A lone pull asked to roll the box: no search, exit 1, and the reason on the console."""
    task = task_file(tmp_path, skeleton=["pull_right"])  # grasp_pull's goal puts another face down
    r = rpo("plan", str(task), "--out", str(tmp_path / "o"))
    assert r.returncode == 1, r.stderr[-2000:]
    assert "pull_right cannot reach the goal from the start: subgoal is not planar" in " ".join(r.stdout.split())
    assert "Traceback" not in r.stderr
