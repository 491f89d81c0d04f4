"""The Python API (package ``rpo``): the objects the CLI uses, overrides, errors, the
plan -> execute lifecycle, and the example script that plans and executes a shipped task
through the API only."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import rpo
import rpo_framework
from rpo_framework import api, cli
from rpo_framework.errors import RpoError
from rpo_framework.registry import get_registry
from rpo_framework.session import RunReport
from rpo_framework.task import Task

ROOT = Path(__file__).resolve().parents[1]
GRASP_PULL = ROOT / "tasks" / "grasp_pull.yaml"


def test_rpo_reexports_the_objects_the_cli_uses():
    assert rpo.load_task is api.load_task and rpo.plan is api.plan and rpo.execute is api.execute
    assert rpo.run is api.run and rpo.task_schema is api.task_schema
    assert rpo.RpoError is RpoError and rpo.Task is Task and rpo.RunReport is RunReport
    assert rpo.registry() is get_registry()
    assert rpo.__version__ == rpo_framework.__version__
    assert set(rpo.__all__) <= set(dir(rpo))


def test_cli_plan_and_run_are_layers_over_rpo_run(monkeypatch, tmp_path, capsys):
    """``rpo plan`` / ``rpo run`` hand the loaded task, seed, execute and gui to rpo.run and
    print the report it returns."""
    calls = []

    def fake_run(task, seed=None, **kwargs):  # a test double of the API's run
        calls.append((task, seed, kwargs))
        return RunReport(task=task.name, seed=7 if seed is None else seed, plan=None, observation=None)

    monkeypatch.setattr(api, "run", fake_run)
    code = cli.main(["plan", str(GRASP_PULL), "--seed", "7", "--json", "--out", str(tmp_path / "p"),
                     "--set", "planner.timeout_s=42"])
    data = json.loads(capsys.readouterr().out)
    assert code == 1 and data["plan_found"] is False and data["seed"] == 7 and data["out"] == str(tmp_path / "p")
    task, seed, kwargs = calls[-1]
    assert isinstance(task, Task) and task.planner.timeout_s == 42 and seed == 7
    assert kwargs["execute"] is False and kwargs["gui"] is False
    assert (tmp_path / "p" / "plan.json").is_file()

    code = cli.main(["run", str(GRASP_PULL), "--json", "--out", str(tmp_path / "r")])
    capsys.readouterr()
    task, seed, kwargs = calls[-1]
    assert code == 1 and seed is None and kwargs["execute"] is True and kwargs["gui"] is False


# ---------------------------------------------------------------------------- load_task


def test_load_task_with_overrides_as_a_mapping_or_as_strings():
    plain = rpo.load_task(GRASP_PULL)
    changes = {"planner.timeout_s": 60, "skeleton.1": "pull_left", "samplers": {"default": "heuristic"},
               "object.shape.size": [0.05, 0.06, 0.07]}
    given = json.loads(json.dumps(changes))
    t = rpo.load_task(GRASP_PULL, overrides=changes)
    assert changes == given  # the caller's mapping is not changed
    assert (t.planner.timeout_s, t.skill_names(), t.samplers.default) == (60, ["grasp_reorient", "pull_left"], "heuristic")
    assert t.object.shape.size == [0.05, 0.06, 0.07] and plain.planner.timeout_s == 300
    s = rpo.load_task(str(GRASP_PULL), overrides=["planner.timeout_s=60", "skeleton.1=pull_left",
                                                  "samplers={default: heuristic}", "object.shape.size=[0.05, 0.06, 0.07]"])
    assert s == t


@pytest.mark.parametrize("path,overrides,expected", [
    ("tasks/nope.yaml", None, "task file not found"),
    (42, None, "expected the path of a task file, got int"),
    (GRASP_PULL, {"skeleton.9": "pull_right"}, "override skeleton.9: no such place in the task"),
    (GRASP_PULL, {"planner.timeout_s": float("nan")}, "override planner.timeout_s: not a finite number"),
    (GRASP_PULL, {"planner.k_max": "many"}, "planner.k_max"),
    (GRASP_PULL, {"samplers.default": "clairvoyant"}, "samplers.default: unknown sampler 'clairvoyant'"),
    (GRASP_PULL, ["planner.timeout_s"], "--set 'planner.timeout_s': expected dotted.key=value"),
    (GRASP_PULL, ["planner.timeout_s=[unclosed"], "--set planner.timeout_s: value is not valid YAML"),
    (GRASP_PULL, "planner.timeout_s=60", "not one string"),
    (GRASP_PULL, [("planner.timeout_s", 60)], "each override must be a 'dotted.key=value' string"),
])
def test_load_task_errors_are_one_rpo_error(path, overrides, expected):
    if isinstance(path, str):
        path = ROOT / path
    with pytest.raises(RpoError) as exc:
        rpo.load_task(path, overrides=overrides)
    assert expected in str(exc.value)


# ------------------------------------------------------------------- plan, execute, run


@pytest.mark.parametrize("call,expected", [
    (lambda: rpo.plan(GRASP_PULL, seed=-1), "seed must be a non-negative integer below 2**63, got -1"),
    (lambda: rpo.plan(GRASP_PULL, seed=2**63), "seed must be a non-negative integer"),
    (lambda: rpo.plan(GRASP_PULL, seed=1.5), "seed must be a non-negative integer"),
    (lambda: rpo.plan(42), "expected a Task (rpo.load_task) or the path of a task file, got int"),
    (lambda: rpo.plan(ROOT / "tasks" / "nope.yaml"), "task file not found"),
    (lambda: rpo.execute("plan"), "execute: expected what rpo.plan returns, got str"),
    (lambda: rpo.run(GRASP_PULL, out_dir=GRASP_PULL), "is a file, not a folder"),
])
def test_bad_arguments_fail_before_anything_is_built(call, expected):
    with pytest.raises(RpoError) as exc:
        call()
    assert expected in str(exc.value)


def test_a_plan_executes_once_and_releases_its_simulator(tmp_path):
    """No plan within the budget: execute runs nothing, reports failure, closes; a second
    execute is an error. run(execute=False) writes the plan's files."""
    task = rpo.load_task(GRASP_PULL, overrides={"planner.timeout_s": 0.001})
    planned = rpo.plan(task, seed=3)
    assert isinstance(planned, rpo.PlannedRun) and not planned.closed
    assert planned.found is False and planned.plan.steps == [] and planned.seed == 3
    assert planned.as_dict()["plan_found"] is False
    report = rpo.execute(planned, out_dir=tmp_path / "x")
    assert planned.closed and report is planned.report
    assert report.success is False and report.executed == [] and report.start_pose is not None
    assert json.loads((tmp_path / "x" / "plan.json").read_text())["found"] is False
    with pytest.raises(RpoError, match="already executed or closed"):
        rpo.execute(planned)

    report = rpo.run(task, seed=3, execute=False, out_dir=tmp_path / "p")
    assert isinstance(report, rpo.RunReport) and report.plan is not None and not report.plan.found
    assert {"plan.json", "stats.json", "scene_0_before.png"} <= {p.name for p in (tmp_path / "p").iterdir()}


# ------------------------------------------------------------------------------ example


EXAMPLE = ROOT / "examples" / "plan_and_execute.py"


def test_the_example_uses_the_python_api_only():
    tree = ast.parse(EXAMPLE.read_text())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert "rpo" in imported
    assert not imported & {"rpo_framework", "rpo_plugins", "subprocess", "typer"}, imported


def test_the_example_plans_and_executes_a_shipped_task(tmp_path):
    """CI: the example script plans and executes tasks/grasp_pull.yaml through the API."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, str(EXAMPLE), "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       cwd=tmp_path, env=env, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "plan found" in r.stdout and "SUCCESS" in r.stdout
    assert "executed 1. grasp_reorient" in r.stdout and "executed 2. pull_right" in r.stdout
    stats = json.loads((tmp_path / "out" / "stats.json").read_text())
    assert stats["success"] and [s["skill"] for s in stats["steps"]] == ["grasp_reorient", "pull_right"]
