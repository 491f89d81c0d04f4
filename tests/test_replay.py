"""``rpo replay RUN_DIR``: a folder it cannot replay is one message and exit 2 (in-process,
through ``rpo_framework.cli.main``); replays of real runs are in tests/test_run_outputs.py."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rpo_framework.cli import main

ROOT = Path(__file__).resolve().parents[1]


def cli(capsys, *args):
    code = main([str(a) for a in args])
    c = capsys.readouterr()
    return code, c.out, c.err


def assert_one_error(code, out, err, expected):
    assert code == 2, (out, err)
    assert "Traceback" not in out + err
    assert err.startswith("error: ") and err.count("error: ") == 1, err
    assert expected in err, err


def run_folder(tmp_path, execution=None, task=True, plan_text=None):
    """A run folder: plan.json with ``execution`` (one good execute call by default) and the
    shipped grasp_pull task as its task.yaml."""
    d = tmp_path / "run"
    d.mkdir()
    if execution is None:
        execution = {"backend": "pybullet", "final_pose": [0.4, 0, 0.13, 0, 0, 0, 1],
                     "steps": [{"skill": "grasp_reorient",
                                "calls": [{"call": "execute", "dt": 0.02, "q": np.zeros((3, 14)).tolist()},
                                          {"call": "step", "seconds": 0.5}]}]}
    data = {"task": "grasp_pull", "seed": 0, "found": True, "steps": []}
    if execution != "absent":
        data["execution"] = execution
    (d / "plan.json").write_text(plan_text if plan_text is not None else json.dumps(data))
    if task:
        (d / "task.yaml").write_text((ROOT / "tasks" / "grasp_pull.yaml").read_text())
    return d


def good_execution(**changes):
    ex = {"backend": "pybullet", "final_pose": [0.4, 0, 0.13, 0, 0, 0, 1],
          "steps": [{"skill": "s", "calls": [{"call": "execute", "dt": 0.02, "q": np.zeros((3, 14)).tolist()}]}]}
    ex.update(changes)
    return ex


@pytest.mark.parametrize("case,make,expected", [
    ("missing", lambda p: p / "nope", "run folder not found"),
    ("a file", lambda p: (p / "f.txt").write_text("x") and p / "f.txt", "is not a run folder (a file"),
    ("empty folder", lambda p: (p / "e").mkdir() or p / "e", "no plan.json"),
    ("plan only", lambda p: run_folder(p, execution="absent"), "nothing to replay: the plan was not executed"),
    ("broken json", lambda p: run_folder(p, plan_text='{"task": '), "not valid JSON"),
    ("binary plan", lambda p: run_folder(p, plan_text="\x00\x01"), "binary data"),
    ("json list", lambda p: run_folder(p, plan_text="[1, 2]"), "expected a JSON object"),
    ("steps not a list", lambda p: run_folder(p, execution=good_execution(steps=3)), "expected an object with a list"),
    ("no calls", lambda p: run_folder(p, execution=good_execution(steps=[{"skill": "s", "calls": []}])),
     "made no simulator calls"),
    ("bad q", lambda p: run_folder(p, execution=good_execution(
        steps=[{"skill": "s", "calls": [{"call": "execute", "dt": 0.02, "q": [[0.0] * 13]}]}])),
     "execution.steps.0.calls.0.q: expected rows of 14 finite joint values"),
    ("nan q", lambda p: run_folder(p, execution=good_execution(
        steps=[{"skill": "s", "calls": [{"call": "execute", "dt": 0.02, "q": [["nan"] * 14]}]}])), "finite joint values"),
    ("bad dt", lambda p: run_folder(p, execution=good_execution(
        steps=[{"skill": "s", "calls": [{"call": "execute", "dt": -1, "q": [[0.0] * 14]}]}])), ".dt: expected a positive"),
    ("unknown call", lambda p: run_folder(p, execution=good_execution(steps=[{"skill": "s", "calls": [{"call": "teleport"}]}])),
     "unknown call 'teleport'"),
    ("bad final pose", lambda p: run_folder(p, execution=good_execution(final_pose=[1, 2])), "execution.final_pose"),
    ("no task", lambda p: run_folder(p, task=False), "no task.yaml"),
    ("other backend", lambda p: run_folder(p, execution=good_execution(backend="sapien")), "executed on 'sapien'"),
])
def test_a_folder_that_cannot_be_replayed_is_one_message(tmp_path, capsys, case, make, expected):
    assert_one_error(*cli(capsys, "replay", make(tmp_path)), expected)


def test_a_broken_task_yaml_is_one_message(tmp_path, capsys):
    d = run_folder(tmp_path)
    (d / "task.yaml").write_text("name: x\nobject: [")
    assert_one_error(*cli(capsys, "replay", d), "invalid task")
