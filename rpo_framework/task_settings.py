"""The run-settings sections of a task: ``planner`` (budgets and seed), ``execution``
(success thresholds, replanning and its ``video``) and ``perception`` (the camera rig and
its depth ``noise``). The task schema (:mod:`rpo_framework.task`) composes them.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, field_validator

from ._checks import _Model
from .trial import SUCCESS_CM, SUCCESS_DEG

#: Planning and replanning budgets, seconds (one day).
MAX_TIMEOUT_S = 86400.0


_Seconds = Annotated[float, Field(gt=0, le=MAX_TIMEOUT_S)]


class PlannerSettings(_Model):
    k_max: int = Field(10, ge=1, le=1000)
    timeout_s: _Seconds = 300.0
    #: On the last step but one, up to this many proposals are asked for per sample kept,
    #: until enough are in hand whose result the last skill can finish (they come first;
    #: ``rpo_framework.planner.plan``); 1: the proposals as they come.
    dead_end_oversample: int = Field(32, ge=1, le=1000)
    seed: int = Field(0, ge=0, le=2**63 - 1)


class VideoSettings(_Model):
    """The run's video, ``execution.mp4`` (``execution.gif`` where OpenCV is not installed):
    the overview camera's picture every ``speed / fps`` seconds of simulated time, played
    at ``fps`` (``speed`` 3: three times as fast as the robot moved), the step and phase written
    on each frame. ``execution.video: false`` (or ``rpo run --no-video``) turns it off."""

    enabled: bool = True
    width: int = Field(288, ge=16, le=1920)
    height: int = Field(216, ge=16, le=1080)
    fps: float = Field(8.0, gt=0, le=60)
    speed: float = Field(3.0, gt=0, le=100)
    format: Literal["auto", "mp4", "gif"] = "auto"


class ExecutionSettings(_Model):
    success_cm: float = Field(SUCCESS_CM, gt=0, le=100)
    success_deg: float = Field(SUCCESS_DEG, gt=0, le=180)
    #: Before each step after the first, look again; when the object is further than
    #: replan_cm / replan_deg from where the plan expects it, plan the rest anew.
    replan: bool = True
    replan_cm: float = Field(1.5, gt=0, le=100)
    replan_deg: float = Field(5.0, gt=0, le=180)
    replan_timeout_s: _Seconds = 60.0
    max_replans: int = Field(3, ge=0, le=100)
    #: A step that missed its subgoal is planned again from where the object is (with the
    #: rest of the skeleton), instead of going on with the next step; one of max_replans.
    retry_missed: bool = True
    video: VideoSettings = Field(default_factory=VideoSettings)

    @field_validator("video", mode="before")
    @classmethod
    def _video_switch(cls, v: Any) -> Any:
        return {"enabled": v} if isinstance(v, bool) else v


class NoiseSettings(_Model):
    """Depth noise: axial sigma = axial_base + axial_quadratic * z^2 (metres), lateral
    pixel jitter sigma (pixels), depth quantisation step (metres, 0 = none)."""

    enabled: bool = False
    axial_base: float = Field(0.0012, ge=0, le=0.1)
    axial_quadratic: float = Field(0.0019, ge=0, le=1.0)
    lateral_px: float = Field(0.5, ge=0, le=50)
    quantization: float = Field(0.001, ge=0, le=0.1)


class PerceptionSettings(_Model):
    width: int = Field(640, ge=16, le=4096)
    height: int = Field(480, ge=16, le=4096)
    fov_deg: float = Field(60.0, gt=1, lt=179)
    n_points: int = Field(100, ge=8, le=100_000)
    noise: NoiseSettings = Field(default_factory=NoiseSettings)
