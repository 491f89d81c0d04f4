"""Basic preconditions on a node's cloud: ``on_surface`` and ``reorient_region``.

* ``on_surface``: the cloud's mean planar position lies within the top face of the surface
  the object rests on (``cloud.surface``, default ``"table"``), shrunk by ``margin``
  metres. Used by the planar skills (pull, push), which slide the object on that surface.
* ``reorient_region``: the cloud's mean planar position lies in a rectangle near the
  front centre of the table that both arms reach (``x_range`` and ``y_range``, metres,
  world frame). Used by grasp-reorient, whose bimanual grasp needs both palms around the
  object.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rpo_framework import hookimpl
from rpo_framework.errors import RpoError
from rpo_framework.interfaces import CloudState, Precondition, PreconditionResult, SampleContext


def _settings(name: str, given: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise RpoError(f"precondition {name!r}: unknown settings {unknown}; known: {', '.join(sorted(defaults))}")
    return {**defaults, **given}


class OnSurface(Precondition):
    """The object's mean position is over the surface it rests on (with a margin)."""

    name = "on_surface"

    def __init__(self, **settings: Any):
        super().__init__(**_settings(self.name, settings, {"margin": 0.02}))

    def check(self, cloud: CloudState, context: SampleContext) -> PreconditionResult:
        surf_name = cloud.surface or "table"
        surf = (context.surfaces or {}).get(surf_name)
        if surf is None:
            return PreconditionResult(False, f"unknown surface {surf_name!r}")
        xy = np.asarray(cloud.points, float)[:, :2].mean(axis=0)
        if surf.contains_xy(xy, margin=float(self.settings["margin"])):
            return PreconditionResult(True)
        return PreconditionResult(False, f"object at ({xy[0]:.2f}, {xy[1]:.2f}) is not over {surf_name!r}")


class ReorientRegion(Precondition):
    """The object's mean position is in the region where both arms can grasp it."""

    name = "reorient_region"

    def __init__(self, **settings: Any):
        s = _settings(self.name, settings, {"x_range": [0.28, 0.46], "y_range": [-0.12, 0.12]})
        for key in ("x_range", "y_range"):
            try:
                lo, hi = (float(v) for v in s[key])
            except (TypeError, ValueError):
                raise RpoError(f"precondition {self.name!r}: {key} must be two numbers [low, high]") from None
            if not lo < hi:
                raise RpoError(f"precondition {self.name!r}: {key} must have low < high")
            s[key] = [lo, hi]
        super().__init__(**s)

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
