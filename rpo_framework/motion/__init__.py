"""Motion generation that does not depend on a simulator: OMPL joint-space planning and
path interpolation (OMPL is imported on first use)."""

from .ompl_planner import interpolate_path, plan_joint_path

__all__ = ["interpolate_path", "plan_joint_path"]
