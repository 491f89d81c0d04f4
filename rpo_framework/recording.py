"""What an execution did to the simulator, recorded for ``plan.json``, replay and the video.

While :meth:`rpo_framework.session.Session.execute` runs a step, the skill gets the
backend through a :class:`RecordingBackend`: everything is the backend's own, except that
every :meth:`~rpo_framework.interfaces.Backend.execute` (a joint trajectory) and
:meth:`~rpo_framework.interfaces.Backend.step` (holding still) is logged, in order, with
its simulated start and end time. Those calls are all that moves the physics during an
execution (the cameras and the collision queries do not), so replaying them in a fresh
scene (:mod:`rpo_framework.replay`) repeats the run without planning.

The simulated clock advances through the backend's ``physics_listener`` (called after
every physics step by the shipped backends), which also drives the video
(:class:`~rpo_framework.video.VideoRecorder`); a backend that never calls it advances
the clock by each trajectory's duration at the end of the call.

The contact phases of a step come from the skill: a palm skill
(:class:`~rpo_framework.skills_base.PalmSkill`) lists its segments in
``ExecutionResult.info["segments"]`` (label, whether the palms hold the object, whether
they touch it); a segment's phase is the time from the start of its first trajectory to
the end of its last.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .geometry import to_pose7
from .interfaces import ExecutionResult, JointTrajectory
from .video import VideoInfo, VideoRecorder

#: Decimals kept in plan.json for times (s). Joint values are written in full (Python's
#: shortest exact float text): a replay of rounded values drifts by about a millimetre
#: (frictional contact amplifies 1e-6 rad), of exact ones it repeats the run bit for bit.
T_DECIMALS = 4


def joint_names() -> list[str]:
    """The 14 arm joints in the order of ``JointTrajectory.q`` (left arm, then right)."""
    from .robot import robot_config

    order = robot_config()["arm_joint_order"]
    return [*order["left"], *order["right"]]


@dataclass
class Call:
    """One call the skill made: ``execute`` (``q`` (T, 14) every ``dt`` seconds) or
    ``step`` (``seconds`` holding still), from ``t_start`` to ``t_end`` simulated."""

    call: str
    label: str
    t_start: float
    t_end: float = 0.0
    q: np.ndarray | None = None
    dt: float | None = None
    seconds: float | None = None
    ok: bool = True

    @property
    def phase(self) -> str:
        return self.label.rsplit(":", 1)[-1] if self.call == "execute" else "settle"

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"call": self.call, "label": self.label, "phase": self.phase,
                             "t_start": round(self.t_start, T_DECIMALS), "t_end": round(self.t_end, T_DECIMALS)}
        if self.call == "execute":
            d["dt"] = self.dt
            d["t"] = np.round(self.t_start + np.arange(len(self.q)) * self.dt, T_DECIMALS).tolist()
            d["q"] = self.q.tolist()
            d["ok"] = bool(self.ok)
        else:
            d["seconds"] = self.seconds
        return d


@dataclass
class StepRecord:
    """One executed step: its calls in order and the skill's segment list."""

    step: int
    skill: str
    arms: tuple[str, ...]
    t_start: float
    t_end: float = 0.0
    calls: list[Call] = field(default_factory=list)
    segments: list[dict[str, Any]] = field(default_factory=list)
    ok: bool = False
    contact_kept: bool = False
    object_pose_after: np.ndarray | None = None

    def contact_phases(self) -> list[dict[str, Any]]:
        """The segments in which the palms touch the object, with their simulated times:
        ``held`` when the object moves with the palms (sticking contact)."""
        out = []
        for seg in self.segments:
            if not seg.get("touching"):
                continue
            calls = [c for c in self.calls if c.call == "execute" and c.phase == seg["label"]]
            if not calls:
                continue
            out.append({"segment": seg["label"], "arms": list(self.arms), "held": bool(seg.get("in_contact")),
                        "t_start": round(calls[0].t_start, T_DECIMALS), "t_end": round(calls[-1].t_end, T_DECIMALS)})
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"step": self.step, "skill": self.skill, "arms": list(self.arms), "ok": bool(self.ok),
                "contact_kept": bool(self.contact_kept), "t_start": round(self.t_start, T_DECIMALS),
                "t_end": round(self.t_end, T_DECIMALS),
                "object_pose_after": (to_pose7(self.object_pose_after).tolist()
                                      if self.object_pose_after is not None else None),
                "segments": self.segments,
                "contact_phases": self.contact_phases(), "calls": [c.as_dict() for c in self.calls]}


@dataclass
class ExecutionRecording:
    """Everything recorded during one execution."""

    backend: str
    joint_names: list[str]
    steps: list[StepRecord]
    final_pose: np.ndarray | None = None
    video: VideoInfo | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"backend": self.backend, "joint_names": self.joint_names,
                "final_pose": to_pose7(self.final_pose).tolist() if self.final_pose is not None else None,
                "steps": [s.as_dict() for s in self.steps]}


class RecordingBackend:
    """The backend as a recorded step's skill sees it: every attribute is the backend's,
    ``execute`` and ``step`` are logged (see the module notes)."""

    def __init__(self, backend: Any, recorder: "ExecutionRecorder"):
        object.__setattr__(self, "_backend", backend)
        object.__setattr__(self, "_recorder", recorder)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._backend, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self._backend, name, value)

    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        return self._recorder._execute(trajectory)

    def step(self, seconds: float) -> None:
        self._recorder._step(seconds)


class ExecutionRecorder:
    """Records an execution on ``backend`` (see the module notes); ``video`` is a
    :class:`~rpo_framework.task_settings.VideoSettings` or ``None`` (no video).

    ``begin_step`` returns the backend to give the step's skill, ``end_step`` takes the
    skill's result; ``close`` stops listening and finishes the video."""

    def __init__(self, backend: Any, video: Any = None):
        self.backend = backend
        self.clock = 0.0
        self._ticks = 0
        self.steps: list[StepRecord] = []
        self._current: StepRecord | None = None
        self._n_steps = 0
        self.video = VideoRecorder(backend, video) if video is not None and video.enabled else None
        self._saved_listener = getattr(backend, "physics_listener", None)
        backend.physics_listener = self._tick
        self._closed = False
        if self.video is not None:
            self.video.set_label("start")
            self.video.advance(0.0)

    # ------------------------------------------------------------------ clock

    def _tick(self, dt: float) -> None:
        self.clock += dt
        self._ticks += 1
        if self.video is not None:
            self.video.advance(self.clock)

    # ------------------------------------------------------------------ steps

    def begin_step(self, index: int, skill: Any, n_steps: int) -> RecordingBackend:
        name = getattr(skill, "name", type(skill).__name__)
        self._current = StepRecord(step=index, skill=name, arms=tuple(getattr(skill, "arms", ())), t_start=self.clock)
        self.steps.append(self._current)
        self._n_steps = n_steps
        self._label("")
        return RecordingBackend(self.backend, self)

    def end_step(self, result: ExecutionResult) -> None:
        st = self._current
        if st is None:
            return
        st.t_end = self.clock
        st.ok, st.contact_kept = bool(result.ok), bool(result.contact_kept)
        st.segments = [dict(s) for s in (result.info or {}).get("segments", [])]
        try:
            st.object_pose_after = np.asarray(self.backend.object_pose(), float)
        except Exception:  # a stand-in without poses
            st.object_pose_after = None
        self._current = None

    def _label(self, phase: str) -> None:
        if self.video is None or self._current is None:
            return
        st = self._current
        self.video.set_label(f"step {st.step + 1}/{self._n_steps} {st.skill}" + (f": {phase}" if phase else ""))

    def _execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        q = np.array(trajectory.q, float)
        call = Call("execute", trajectory.label, self.clock, q=q, dt=float(trajectory.dt))
        self._log(call)
        ticks = self._ticks
        res = self.backend.execute(trajectory)
        if self._ticks == ticks:  # the backend does not report its physics steps
            self._advance_by(float((res.info or {}).get("duration_s", (len(q) - 1) * call.dt)))
        call.t_end, call.ok = self.clock, bool(res.ok)
        return res

    def _step(self, seconds: float) -> None:
        call = Call("step", "settle", self.clock, seconds=float(seconds))
        self._log(call)
        ticks = self._ticks
        self.backend.step(seconds)
        if self._ticks == ticks:
            self._advance_by(max(0.0, float(seconds)))
        call.t_end = self.clock

    def _log(self, call: Call) -> None:
        if self._current is None:  # a call outside a step (not from Session.execute)
            self.steps.append(StepRecord(step=-1, skill="", arms=(), t_start=self.clock))
            self._current = self.steps[-1]
        self._current.calls.append(call)
        self._label(call.phase)

    def _advance_by(self, seconds: float) -> None:
        self.clock += seconds
        if self.video is not None:
            self.video.advance(self.clock)

    # ------------------------------------------------------------------ the end

    def close(self) -> ExecutionRecording:
        """Stop listening, finish the video; the recording."""
        if not self._closed:
            self._closed = True
            self.backend.physics_listener = self._saved_listener
            if self.video is not None:
                self.video.set_label("end")
                self.video.finish()
        try:
            final = np.asarray(self.backend.object_pose(), float)
        except Exception:  # a backend already closed
            final = None
        return ExecutionRecording(backend=getattr(self.backend, "name", ""), joint_names=joint_names(),
                                  steps=[s for s in self.steps if s.calls or s.step >= 0], final_pose=final,
                                  video=self.video.info if self.video is not None else None)
