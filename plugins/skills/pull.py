"""Pull (right / left): one palm on top of the object, facing down, drags it in SE(2).

The palm lands on the object's top face (``T_pc[:3, 1]`` close to world ``+z``: the pad
presses down), presses through the wrist compliance and ``press_depth`` (1 mm) beyond it,
and drags the object along a planar path: the centroid on a straight line, the yaw
slerped about it. Sticking holds because the pad-object friction (1.0 x 0.5) is five times
the object-table friction (0.5 x 0.2) under the same normal force. A subgoal with more
than ``max_tilt_deg`` of tilt or ``max_lift`` of vertical motion is refused.

``params.T_pc`` holds one entry, for the skill's arm (``"right"`` for ``pull_right``); the
palm front ``T_pc[:3, 2]`` is horizontal (the right arm reaches palm fronts pointing about
+x..+y, the left arm +x..-y).

Settings: those of every palm skill (:class:`~rpo_framework.skills_base.PalmSkillSettings`)
as they are.
"""

from __future__ import annotations

from rpo_framework import hookimpl
from rpo_framework.skills_base import PlanarPalmSkill


class _Pull(PlanarPalmSkill):
    default_preconditions = ["on_surface"]


class PullRight(_Pull):
    """Pull with the right palm."""

    name = "pull_right"
    arms = ("right",)


class PullLeft(_Pull):
    """Pull with the left palm."""

    name = "pull_left"
    arms = ("left",)


@hookimpl
def rpo_register_skills():
    return [PullRight, PullLeft]
