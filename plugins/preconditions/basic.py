"""Basic preconditions on a node's cloud: ``on_surface`` and ``reorient_region``.

* ``on_surface``: the cloud's mean planar position lies within the top face of the surface
  the object rests on (``cloud.surface``, default ``"table"``), shrunk by ``margin``
  metres. Used by the planar skills (pull, push), which slide the object on that surface.
* ``reorient_region``: the cloud's mean planar position lies in a rectangle near the
  front centre of the table that both arms reach (``x_range`` and ``y_range``, metres,
  world frame). Used by grasp-reorient, whose bimanual grasp needs both palms around the
  object.

Settings: :class:`OnSurfaceSettings` (``margin``, 0.02 m) and :class:`ReorientRegionSettings`
(``x_range`` [0.28, 0.46], ``y_range`` [-0.12, 0.12]).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field, field_validator

from rpo_framework import hookimpl
from rpo_framework.interfaces import CloudState, Precondition, PreconditionResult, SampleContext
from rpo_framework.settings import PluginSettings


class OnSurfaceSettings(PluginSettings):
    margin: float = Field(0.02, description="m the top face is shrunk by")


class OnSurface(Precondition):
    """The object's mean position is over the surface it rests on (with a margin)."""

    name = "on_surface"
    Settings = OnSurfaceSettings

    def check(self, cloud: CloudState, context: SampleContext) -> PreconditionResult:
        surf_name = cloud.surface or "table"
        surf = (context.surfaces or {}).get(surf_name)
        if surf is None:
            return PreconditionResult(False, f"unknown surface {surf_name!r}")
        xy = np.asarray(cloud.points, float)[:, :2].mean(axis=0)
        if surf.contains_xy(xy, margin=float(self.settings["margin"])):
            return PreconditionResult(True)
        return PreconditionResult(False, f"object at ({xy[0]:.2f}, {xy[1]:.2f}) is not over {surf_name!r}")


class ReorientRegionSettings(PluginSettings):
    x_range: list[float] = Field([0.28, 0.46], description="m, world x: [low, high]")
    y_range: list[float] = Field([-0.12, 0.12], description="m, world y: [low, high]")

    @field_validator("x_range", "y_range")
    @classmethod
    def _low_high(cls, v: list[float]) -> list[float]:
        if len(v) != 2:
            raise ValueError("must be two numbers [low, high]")
        if not v[0] < v[1]:
            raise ValueError("must have low < high")
        return v


class ReorientRegion(Precondition):
    """The object's mean position is in the region where both arms can grasp it."""

    name = "reorient_region"
    Settings = ReorientRegionSettings

    def check(self, cloud: CloudState, context: SampleContext) -> PreconditionResult:
        x, y = np.asarray(cloud.points, float)[:, :2].mean(axis=0)
        (x0, x1), (y0, y1) = self.settings["x_range"], self.settings["y_range"]
        if x0 <= x <= x1 and y0 <= y <= y1:
            return PreconditionResult(True)
        return PreconditionResult(False, f"object at ({x:.2f}, {y:.2f}) is outside the reorient region "
                                         f"x {x0:.2f}..{x1:.2f}, y {y0:.2f}..{y1:.2f}")


@hookimpl
def rpo_register_preconditions():
    return [OnSurface, ReorientRegion]
