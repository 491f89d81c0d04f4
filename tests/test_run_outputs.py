"""What a shipped run leaves in its folder besides the report: the video, plan.glb, the
joint trajectories in plan.json, and a replay of them that ends where the run did.

Every test reads the runs of the ``shipped_runs`` batch (``tests/plugins/shipped_runs.py``:
``rpo run tasks/T.yaml --json --out OUT``, with ``--set backend=sapien`` for SAPIEN); only the
replays simulate again."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from rpo_framework.cli import main
from rpo_framework.plan3d import step_node_name
from rpo_framework.replay import MATCH_CM, MATCH_DEG, replay_run
from rpo_framework.video import BANNER_H
from video_frames import read_mp4


def outputs(shipped_runs, task, backend):
    r, out = shipped_runs[(task, backend)]
    assert r.returncode == 0, r.stderr[-2000:]
    return out, json.loads((out / "plan.json").read_text()), json.loads((out / "stats.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("task", ["grasp_pull", "pull_grasp"])
def test_a_pybullet_run_is_filmed(shipped_runs, task):
    out, plan, stats = outputs(shipped_runs, task, "pybullet")
    video = stats["video"]
    assert video["file"] == "execution.mp4" and video["reason"] == ""
    frames = read_mp4(out / "execution.mp4")
    assert len(frames) == video["frames"] > 10 and frames[0].shape == (video["height"], video["width"], 3) == (216, 288, 3)
    # the whole execution is filmed: one frame every speed / fps simulated seconds
    end = plan["execution"]["steps"][-1]["t_end"]
    assert video["filmed_s"] == pytest.approx(end, abs=0.01)
    assert video["frames"] == pytest.approx(end / (video["speed"] / video["fps"]) + 2, abs=1.5)
    # the robot moves: frames differ below the banner, and the banner carries text
    body = [f[BANNER_H:].astype(int) for f in frames]
    assert max(np.abs(b - body[0]).mean() for b in body) > 2.0
    assert all((f[:BANNER_H].min(axis=2) > 150).sum() > 20 for f in frames[::10])


@pytest.mark.slow
@pytest.mark.parametrize("task,backend", [("grasp_pull", "pybullet"), ("pull_grasp", "sapien")])
def test_plan_glb_has_a_node_per_step(shipped_runs, task, backend):
    out, plan, _ = outputs(shipped_runs, task, backend)
    scene = trimesh.load(out / "plan.glb")
    names = [step_node_name(i, s["skill"]) for i, s in enumerate(plan["steps"])]
    assert set(names) <= set(scene.graph.nodes)
    palms = sum(len(s["contacts"]) for s in plan["steps"])
    assert len(scene.geometry) == 1 + 1 + len(names) + palms  # table, observed cloud, a cloud per step, palms


@pytest.mark.slow
@pytest.mark.parametrize("task,backend", [("pull_grasp", "pybullet"), ("grasp_pull", "sapien")])
def test_plan_json_has_the_joint_trajectories_and_contact_phases(shipped_runs, task, backend):
    _, plan, _ = outputs(shipped_runs, task, backend)
    ex = plan["execution"]
    assert ex["backend"] == backend and len(ex["joint_names"]) == 14
    assert [s["skill"] for s in ex["steps"]] == [s["skill"] for s in plan["steps"]]
    t = 0.0
    for st in ex["steps"]:
        assert st["ok"] and st["calls"]
        for c in st["calls"]:
            assert c["t_start"] == pytest.approx(t, abs=1e-3) and c["t_end"] >= c["t_start"]
            t = c["t_end"]
            if c["call"] == "execute":
                q = np.asarray(c["q"])
                assert q.shape == (len(c["t"]), 14) and np.all(np.diff(c["t"]) > 0)
        phases = st["contact_phases"]
        held = [p for p in phases if p["held"]]
        assert phases[0]["segment"] == "press" and held  # the palms touch, then move the object
        assert all(p["t_start"] < p["t_end"] for p in phases)
        assert st["t_start"] <= phases[0]["t_start"] and phases[-1]["t_end"] <= st["t_end"]
    assert len(ex["final_pose"]) == 7


@pytest.mark.slow
def test_a_sapien_run_without_a_render_device_says_it_has_no_video(shipped_runs):
    from rpo_plugins.backends.sapien_backend import render_available

    out, _, stats = outputs(shipped_runs, "grasp_pull", "sapien")
    if render_available():
        assert (out / "execution.mp4").is_file() and stats["video"]["frames"] > 10
    else:
        assert not list(out.glob("execution.*")) and stats["video"]["frames"] == 0
        assert "no render device" in stats["video"]["reason"]


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["pybullet", "sapien"])
def test_a_replay_ends_where_the_run_did(shipped_runs, backend):
    out, plan, _ = outputs(shipped_runs, "grasp_pull", backend)
    res = replay_run(out)
    assert res.backend == backend and res.steps == len(plan["execution"]["steps"])
    assert res.error_cm <= MATCH_CM and res.error_deg <= MATCH_DEG, (res.error_cm, res.error_deg)
    assert MATCH_CM == 1.0 and MATCH_DEG == 5.0


@pytest.mark.slow
def test_rpo_replay_json(shipped_runs, capsys):
    out, _, _ = outputs(shipped_runs, "pull_grasp", "pybullet")
    code = main(["replay", str(out), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["matches"] and d["error_cm"] <= 1.0 and d["error_deg"] <= 5.0
    assert d["task"] == "pull_grasp" and len(d["final_pose"]) == 7
    assert [e["skill"] for e in d["per_step"]] == ["pull_right", "grasp_reorient"]
    assert all(e["error_cm"] <= 1.0 and e["error_deg"] <= 5.0 for e in d["per_step"])
