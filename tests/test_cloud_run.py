"""End to end: save a simulated observation as a cloud, plan for it with ``--cloud`` and
execute the plan in the simulator with the true object (``docs/clouds.md``)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: a camera 0.8 m above the table's front, a quarter turn about z: the file holds the points
#: in its frame, --cloud-frame maps them back to the world
CAMERA = "0.4 0.0 0.8 0 0 0.7071068 0.7071068"


def run(*args, timeout=600):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout)


@pytest.mark.slow
def test_a_plan_from_a_saved_cloud_executes_with_the_true_object(tmp_path):
    cloud, out = tmp_path / "cam.ply", tmp_path / "out"
    saved = run("examples/save_cloud.py", "tasks/pull_grasp.yaml", "--out", str(cloud), "--drop", "0.3",
                "--frame", CAMERA)
    assert saved.returncode == 0, saved.stderr[-2000:]
    assert "dropped" in saved.stdout and cloud.is_file()

    r = run("-m", "rpo_framework.cli", "run", "tasks/pull_grasp.yaml", "--cloud", str(cloud), "--cloud-frame", CAMERA,
            "--json", "--out", str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    data = json.loads(r.stdout)
    assert data["plan_found"] and data["success"]
    assert data["pose_error_cm"] <= 3.0 and data["pose_error_deg"] <= 20.0
    assert [s["skill"] for s in data["steps"]] == ["pull_right", "grasp_reorient"]
    assert [e["step"] for e in data["executed"]] == [0, 1]
    c = data["cloud"]
    assert c["file"] == str(cloud) and c["surface"] == "table" and c["frame"] is not None
    assert 2000 < c["points"] < 3000  # about 70 % of the ~3 700 points the cameras see
    assert c["pose_vs_true_object"]["cm"] < 0.5  # the cloud's object frame is where the true box is
    plan = json.loads((out / "plan.json").read_text())
    assert plan["found"] and plan["cloud"]["points"] == c["points"]
    files = {p.name for p in out.iterdir()}
    assert {"plan.json", "stats.json", "scene_0_before.png", "plan_1_pull_right.png", "plan_2_grasp_reorient.png",
            "scene_1_after_pull_right.png", "scene_2_after_grasp_reorient.png"} <= files
