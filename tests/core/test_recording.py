"""Recording an execution: the simulator calls, their simulated times, the contact phases,
the video (MP4 and GIF) and the run folder's files, on a scripted stand-in for a backend
(the real backends are filmed by the shipped runs, tests/test_run_outputs.py)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from rpo_framework.interfaces import ExecutionResult, JointTrajectory
from rpo_framework.recording import ExecutionRecorder, joint_names
from rpo_framework.report import write_outputs
from rpo_framework.session import RunReport
from rpo_framework.task import VideoSettings, parse_task
from rpo_framework.video import BANNER_H
from video_frames import read_mp4

ROOT = Path(__file__).resolve().parents[2]


class FilmedBackend:
    """A stand-in backend: the arms jump to each waypoint, a physics step every 10 ms; its
    picture is grey with a black square whose column follows joint 0."""

    name = "stand-in"
    time_step = 0.01
    no_video_reason = "a stand-in without a camera"

    def __init__(self, film: bool = True, ticks: bool = True):
        self.q = np.zeros(14)
        self.T = np.eye(4)
        self.film, self.ticks = film, ticks
        self.physics_listener = None
        self.drawn = 0

    def _steps(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.time_step))):
            if self.ticks and self.physics_listener is not None:
                self.physics_listener(self.time_step)

    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        for row in np.asarray(trajectory.q):
            self.q = np.array(row, float)
            self._steps(trajectory.dt)
        return ExecutionResult(ok=True, info={"duration_s": len(trajectory.q) * trajectory.dt})

    def step(self, seconds: float) -> None:
        self._steps(seconds)

    def robot_configuration(self) -> np.ndarray:
        return self.q

    def object_pose(self) -> np.ndarray:
        return self.T

    def video_frame(self, width: int, height: int):
        if not self.film:
            return None
        self.drawn += 1
        img = np.full((height, width, 3), 180, np.uint8)
        u = int(np.clip(self.q[0] * 100, 0, width - 20))
        img[100:120, u:u + 20] = 0
        return img


def sweep(seconds: float, dt: float = 0.02) -> np.ndarray:
    """A trajectory moving joint 0 by 1 rad per second."""
    n = int(round(seconds / dt)) + 1
    q = np.zeros((n, 14))
    q[:, 0] = np.linspace(0.0, seconds, n)
    return q


SEGMENTS = [{"label": "approach", "in_contact": False, "touching": False},
            {"label": "press", "in_contact": False, "touching": True},
            {"label": "manipulate", "in_contact": True, "touching": True},
            {"label": "release", "in_contact": False, "touching": False}]


def record_one_step(backend, video=None):
    """One step of a stand-in palm skill: approach 0.5 s, press 0.2 s, manipulate in two
    chunks of 0.5 s, release 0.3 s (each 20 ms longer: the last waypoint is held for its dt),
    then 0.38 s holding still: 2.48 s in all."""
    rec = ExecutionRecorder(backend, video)
    skill = SimpleNamespace(name="pull_right", arms=("right",))
    b = rec.begin_step(0, skill, n_steps=1)
    for label, seconds in [("approach", 0.5), ("press", 0.2), ("manipulate", 0.5), ("manipulate", 0.5),
                           ("release", 0.3)]:
        b.execute(JointTrajectory(q=sweep(seconds) + backend.q[0] * np.eye(14)[0], dt=0.02, label=f"pull_right:{label}"))
    b.step(0.38)
    rec.end_step(ExecutionResult(ok=True, contact_kept=True, info={"segments": SEGMENTS}))
    return rec.close()


def test_the_calls_are_logged_in_order_with_their_simulated_times():
    backend = FilmedBackend()
    recording = record_one_step(backend)
    assert backend.physics_listener is None  # the recorder stopped listening
    (st,) = recording.steps
    assert [(c.call, c.phase) for c in st.calls] == [("execute", "approach"), ("execute", "press"),
                                                     ("execute", "manipulate"), ("execute", "manipulate"),
                                                     ("execute", "release"), ("step", "settle")]
    ends = [c.t_end for c in st.calls]
    assert np.allclose(ends, np.cumsum([0.52, 0.22, 0.52, 0.52, 0.32, 0.38]), atol=1e-9)
    assert all(a.t_end == b.t_start for a, b in zip(st.calls, st.calls[1:]))
    d = json.loads(json.dumps(recording.as_dict()))
    assert d["joint_names"] == joint_names() and len(d["joint_names"]) == 14
    call = d["steps"][0]["calls"][0]
    assert np.array_equal(np.asarray(call["q"]), st.calls[0].q)  # joint values in full
    assert len(call["t"]) == len(call["q"]) and call["t"][1] - call["t"][0] == pytest.approx(0.02)
    assert d["steps"][0]["calls"][-1] == {"call": "step", "label": "settle", "phase": "settle",
                                          "t_start": pytest.approx(2.1), "t_end": pytest.approx(2.48),
                                          "seconds": 0.38}


def test_contact_phases_are_the_touching_segments_with_their_times():
    phases = record_one_step(FilmedBackend()).steps[0].contact_phases()
    assert [(p["segment"], p["held"], p["arms"]) for p in phases] == [("press", False, ["right"]),
                                                                      ("manipulate", True, ["right"])]
    assert phases[0]["t_start"] == pytest.approx(0.52) and phases[0]["t_end"] == pytest.approx(0.74)
    assert phases[1]["t_start"] == pytest.approx(0.74) and phases[1]["t_end"] == pytest.approx(1.78)


def test_a_backend_that_does_not_report_physics_steps_advances_by_the_trajectories():
    st = record_one_step(FilmedBackend(ticks=False)).steps[0]
    assert st.calls[0].t_end == pytest.approx(0.52) and st.calls[-1].t_end == pytest.approx(2.48)


def test_the_video_films_the_motion_with_the_step_written_on_it():
    backend = FilmedBackend()
    recording = record_one_step(backend, VideoSettings(width=320, height=240, fps=10, speed=1.0, format="mp4"))
    info = recording.video
    assert info.format == "mp4" and info.path.name == "execution.mp4" and info.path.is_file()
    # a frame at 0, 0.1, ..., 2.4 s of simulated time and one at the end (2.48 s)
    assert info.frames == 26 and info.duration_s == pytest.approx(2.48)
    frames = read_mp4(info.path)
    assert len(frames) == info.frames and frames[0].shape == (240, 320, 3)
    # the square moves with joint 0 (1 rad/s, 100 px per rad): further right later on
    cols = [np.flatnonzero(f[110].astype(int).sum(axis=1) < 150).mean() for f in (frames[2], frames[6])]
    assert cols[1] > cols[0] + 20
    # the banner: dark, with light text on it (the step), above the picture
    banner = frames[8][:BANNER_H].astype(int)
    assert np.median(banner) < 60 and (banner.min(axis=2) > 150).sum() > 30
    assert info.render_s > 0 and info.rendered == backend.drawn


def test_a_still_scene_is_drawn_once():
    backend = FilmedBackend()
    rec = ExecutionRecorder(backend, VideoSettings(fps=10, speed=1.0))
    b = rec.begin_step(0, SimpleNamespace(name="s", arms=()), n_steps=1)
    b.step(1.95)
    info = rec.close().video
    assert info.frames == 21 and info.rendered == 1  # at 0, 0.1, ..., 1.9 s and the end


def test_gif_video():
    from PIL import Image

    info = record_one_step(FilmedBackend(), VideoSettings(width=320, height=240, fps=5, speed=2.0, format="gif")).video
    assert info.path.suffix == ".gif"
    with Image.open(info.path) as im:
        assert im.n_frames == info.frames == 8 and im.size == (320, 240)
        assert im.info["duration"] == 200


def test_a_backend_that_cannot_film_gives_the_reason_and_no_file():
    recording = record_one_step(FilmedBackend(film=False), VideoSettings())
    assert recording.video.path is None and recording.video.frames == 0
    assert "cannot film (a stand-in without a camera)" in recording.video.reason
    assert len(recording.steps[0].calls) == 6  # the trajectories are recorded all the same


def test_video_settings_in_a_task():
    base = yaml.safe_load((ROOT / "tasks" / "grasp_pull.yaml").read_text())
    t = parse_task(base)
    assert t.execution.video.enabled and (t.execution.video.width, t.execution.video.height) == (288, 216)
    assert not parse_task(base, ["execution.video=false"]).execution.video.enabled
    assert parse_task(base, ["execution.video.fps=4"]).execution.video.fps == 4


def test_write_outputs_moves_the_video_and_writes_the_trajectories(tmp_path):
    task = parse_task(yaml.safe_load((ROOT / "tasks" / "grasp_pull.yaml").read_text()))
    recording = record_one_step(FilmedBackend(), VideoSettings(fps=5))
    tmp_video = recording.video.path
    report = RunReport(task=task.name, seed=0, plan=None, observation=None, task_spec=task, recording=recording,
                       wall_s=10.0)
    write_outputs(report, tmp_path)
    assert (tmp_path / "execution.mp4").is_file() and not tmp_video.exists()
    plan = json.loads((tmp_path / "plan.json").read_text())
    ex = plan["execution"]
    assert ex["backend"] == "stand-in" and [c["phase"] for c in ex["steps"][0]["calls"]][-1] == "settle"
    assert ex["steps"][0]["contact_phases"][1]["segment"] == "manipulate"
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["video"]["file"] == "execution.mp4" and stats["video"]["frames"] == recording.video.frames
    assert stats["video"]["share_of_run"] == pytest.approx(recording.video.total_s / 10.0, abs=1e-4)
    assert parse_task(yaml.safe_load((tmp_path / "task.yaml").read_text())) == task


def test_without_opencv_auto_is_a_gif_and_mp4_is_refused(monkeypatch):
    from rpo_framework import video as video_mod
    from rpo_framework.errors import RpoError

    monkeypatch.setattr(video_mod, "mp4_available", lambda: False)
    info = record_one_step(FilmedBackend(), VideoSettings(format="auto")).video
    assert info.path.suffix == ".gif" and "GIF instead of MP4" in info.notes[0]
    with pytest.raises(RpoError, match="format mp4 needs OpenCV"):
        ExecutionRecorder(FilmedBackend(), VideoSettings(format="mp4"))


def test_a_failing_encoder_stops_the_video_not_the_execution(monkeypatch):
    from rpo_framework import video as video_mod

    class Full:
        suffix, path = ".mp4", None

        def __init__(self, *a):
            self.n = 0

        def add(self, rgb):
            self.n += 1
            if self.n > 3:
                raise OSError("No space left on device")

        def close(self):
            pass

    monkeypatch.setattr(video_mod, "_Mp4", Full)
    recording = record_one_step(FilmedBackend(), VideoSettings(fps=10, speed=1.0))
    assert "the video stopped at" in recording.video.reason and "No space left" in recording.video.reason
    assert recording.video.frames == 3 and len(recording.steps[0].calls) == 6
