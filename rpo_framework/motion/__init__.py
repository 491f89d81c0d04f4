"""Motion that does not depend on a simulator.

* :mod:`.cartesian` — the motion model: a skill's :class:`CartesianMotion` of
  :class:`MotionSegment` phases, and the :class:`FeasibilitySettings` FeasibleMotion
  checks it with (:mod:`rpo_framework.feasibility`);
* :mod:`.transit` — :class:`Transit`, the connecting stage: collision-free moves between
  configurations (straight joint lines, OMPL plans, via configurations);
* :mod:`.ompl_planner` — OMPL joint-space planning and path interpolation (OMPL is
  imported on first use).
"""

from .cartesian import CartesianMotion, FeasibilitySettings, MotionSegment, Pair
from .ompl_planner import interpolate_path, plan_joint_path
from .transit import Transit, TransitPlan, TransitSettings

__all__ = [
    "CartesianMotion",
    "FeasibilitySettings",
    "MotionSegment",
    "Pair",
    "Transit",
    "TransitPlan",
    "TransitSettings",
    "interpolate_path",
    "plan_joint_path",
]
