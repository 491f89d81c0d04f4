"""The example plugin package installs the way a user installs it and rpo finds it."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "examples" / "skill_plugin_template"


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """pip-install the template (no dependencies: rpo is already here) into a folder of
    its own, so the test environment is left as it was."""
    target = tmp_path_factory.mktemp("site")
    src = tmp_path_factory.mktemp("src") / "template"
    shutil.copytree(TEMPLATE, src, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--quiet",
                        "--target", str(target), str(src)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    env = {**os.environ, "PYTHONPATH": str(target) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return env


def rpo(env, *args):
    return subprocess.run([sys.executable, "-m", "rpo_framework.cli", *args], capture_output=True, text=True, env=env,
                          cwd=ROOT)


def test_rpo_plugins_lists_the_template(installed):
    r = rpo(installed, "plugins", "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    mine = {(d["kind"], d["name"]): d for d in data if d["distribution"] == "rpo-example-skills"}
    assert ("skill", "lift_turn") in mine and ("precondition", "low_object") in mine
    assert mine[("skill", "lift_turn")]["version"] == "0.1.0"
    assert ("backend", "pybullet") in {(d["kind"], d["name"]) for d in data}


def test_a_task_can_name_the_template_plugins(installed):
    task = TEMPLATE / "tasks" / "lift_turn.yaml"
    r = rpo(installed, "validate", str(task))
    assert r.returncode == 0, r.stderr
    assert "lift_turn" in r.stdout
    # without the package the same task is refused, naming the missing skill
    r = rpo(dict(os.environ), "validate", str(task))
    assert r.returncode == 2 and "unknown skill 'lift_turn'" in r.stderr


@pytest.mark.slow
def test_the_template_skill_plans_and_executes(installed, tmp_path):
    r = rpo(installed, "run", str(TEMPLATE / "tasks" / "lift_turn.yaml"), "--json", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr[-2000:]
    data = json.loads(r.stdout)
    assert data["success"] and [s["skill"] for s in data["steps"]] == ["lift_turn"]
