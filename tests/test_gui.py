"""`rpo run --gui` / `gui=True`: without a display (or with one that cannot be reached) one
clear message and exit status 2, before anything is planned or written; the viewer's
pieces that run headless (debug drawing calls, the step shown before it executes, real-time
pacing on a fake clock). The window itself needs a screen and is not opened here."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rpo
from rpo_framework.interfaces import CloudState, SkillParams
from rpo_framework.planner import PlanStep
from rpo_framework.session import CLOUD_AFTER_RGB, CLOUD_BEFORE_RGB, show_step
from rpo_plugins.backends import _gui

ROOT = Path(__file__).resolve().parents[1]
GRASP_PULL = ROOT / "tasks" / "grasp_pull.yaml"


def no_display_env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    return {**env, **extra}


@pytest.mark.parametrize("backend,env,expected", [
    ("pybullet", {}, "the pybullet GUI (--gui, backend_settings.gui) cannot open: no display"),
    # an X server that is not there: pybullet would print "cannot connect to X server" and end the process
    ("pybullet", {"DISPLAY": "unix:4999"}, "cannot connect to the X server of DISPLAY=unix:4999"),
    ("sapien", {}, "the SAPIEN viewer (--gui, backend_settings.gui) cannot open: no display"),
])
def test_gui_without_a_display_is_one_message_and_exit_2(tmp_path, backend, env, expected):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "rpo_framework.cli", "run", str(GRASP_PULL), "--gui", "--out", str(out),
                        "--set", f"backend={backend}"], capture_output=True, text=True, cwd=ROOT,
                       env=no_display_env(**env), timeout=300)
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.count("error: ") == 1 and expected in r.stderr and "run without --gui" in r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert not out.exists()  # nothing planned, nothing written


def test_api_gui_without_a_display_raises_and_leaves_the_task_alone(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    task = rpo.load_task(GRASP_PULL)
    with pytest.raises(rpo.RpoError, match="no display"):
        rpo.plan(task, gui=True)
    with pytest.raises(rpo.RpoError, match="no display"):
        rpo.run(task, gui=True)
    assert "gui" not in task.backend_settings


def _step() -> PlanStep:
    pts = np.random.default_rng(0).uniform(-0.03, 0.03, (5000, 3)) + [0.4, 0.0, 0.14]
    T_o = np.eye(4)
    T_o[:3, 3] = [0.05, 0.0, 0.0]
    cloud = CloudState(points=pts, points_ds=pts[:100], T_from_root=np.eye(4))
    after = CloudState(points=pts + T_o[:3, 3], points_ds=pts[:100] + T_o[:3, 3], T_from_root=T_o)
    return PlanStep(skill="pull_right", params=SkillParams(T_o=T_o, T_pc={"right": np.eye(4)}),
                    cloud_before=cloud, cloud_after=after)


def test_a_step_is_shown_with_its_clouds_and_palm_contacts():
    drawn = []

    class Recorder:  # a test double of a backend with a viewer
        def draw(self, points=(), frames=()):
            drawn.append((points, frames))

    step = _step()
    show_step(Recorder(), step)
    (points, frames), = drawn
    assert [rgb for _, rgb in points] == [CLOUD_BEFORE_RGB, CLOUD_AFTER_RGB]
    before, after = points[0][0], points[1][0]
    assert 0 < len(before) <= 2000 and np.allclose(after - before, step.params.T_o[:3, 3])
    assert len(frames) == 1 and np.array_equal(frames[0], np.eye(4))
    show_step(object(), step)  # a backend without draw shows nothing


def test_pybullet_draw_headless_leaves_the_scene_unchanged():
    from rpo_plugins.backends.pybullet_backend import PybulletBackend

    backend = PybulletBackend()
    try:
        backend.build_scene(rpo.load_task(GRASP_PULL))
        pose, picture = backend.object_pose(), backend.render(160, 120)
        step = _step()
        backend.draw(points=[(step.cloud_before.points, CLOUD_BEFORE_RGB), (np.zeros((0, 3)), CLOUD_AFTER_RGB)],
                     frames=[np.eye(4)])
        backend.draw()
        assert np.array_equal(backend.object_pose(), pose) and np.array_equal(backend.render(160, 120), picture)
    finally:
        backend.close()


def test_pybullet_paced_steps_stop_with_one_message_when_the_window_is_closed():
    """The GUI's pacing on a DIRECT client (gui switched on after the build): steps run
    paced; a client that pybullet disconnected (the window closed) stops the run with an
    RpoError, and the backend still closes."""
    import pybullet as pb

    from rpo_plugins.backends.pybullet_backend import PybulletBackend

    backend = PybulletBackend()
    try:
        backend.build_scene(rpo.load_task(GRASP_PULL))
        backend.gui = True
        backend.step(0.05)  # 12 paced physics steps
        pb.disconnect(physicsClientId=backend._phys.cid)  # as pybullet does when its window is closed
        with pytest.raises(rpo.RpoError, match="the pybullet window was closed"):
            backend.step(0.05)
    finally:
        backend.close()


def test_real_time_pacer_waits_for_the_wall_clock(monkeypatch):
    """On a fake clock: steps faster than real time are held back to it, a slow step is not
    made up for, and the viewer is redrawn at most fps times a second."""
    clock = {"t": 100.0}
    slept = []

    def sleep(s):
        slept.append(s)
        clock["t"] += s

    monkeypatch.setattr(_gui.time, "perf_counter", lambda: clock["t"])
    monkeypatch.setattr(_gui.time, "sleep", sleep)
    frames = []
    pace = _gui.RealTimePacer(0.01, redraw=lambda: frames.append(clock["t"]), fps=50)
    for _ in range(100):  # instantaneous steps of 10 ms each: one second of simulated time
        pace.tick()
    assert clock["t"] == pytest.approx(101.0) and len(frames) == 50
    slept.clear()
    clock["t"] += 5.0  # a step that took 5 s of wall time
    pace.tick()
    assert slept == []  # nothing to wait for, and the 5 s are not made up for ...
    pace.tick()
    assert sum(slept) == pytest.approx(0.01)  # ... the next step is paced again


def test_display_checks(monkeypatch):
    monkeypatch.setattr(_gui.sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert "neither DISPLAY nor WAYLAND_DISPLAY" in _gui.display_problem()
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert _gui.display_problem() is None
    assert "DISPLAY is not set" in _gui.x11_problem()  # pybullet's window needs X11 (XWayland)
    monkeypatch.setattr(_gui.sys, "platform", "darwin")
    monkeypatch.delenv("WAYLAND_DISPLAY")
    assert _gui.display_problem() is None and _gui.x11_problem() is None
