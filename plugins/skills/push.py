"""Push (right / left): one palm on a side face of the object pushes it in SE(2).

The palm faces a side face (``T_pc[:3, 1]`` horizontal: the face's outward normal), its
front ``T_pc[:3, 2]`` pointing down so that the wrist stays above the object. It only
touches the face (``press_depth`` 2 mm, not through the wrist compliance: pressing a free
object just moves it) and moves the object along a planar path with the palm held fixed
to it; the motion's component along ``-T_pc[:3, 1]`` is what pushes, small sideways and yaw
components are carried by the pad's friction. The pad reaches 2.5 cm below its centre
along the front, so the contact must be at least that high above the surface:
FeasibleMotion rejects palms that would touch it.

``params.T_pc`` holds one entry, for the skill's arm (``"right"`` for ``push_right``).

Settings (:class:`PushSettings`): those of every palm skill
(:class:`~rpo_framework.skills_base.PalmSkillSettings`), pressing 2 mm and not through the
compliance.
"""

from __future__ import annotations

from pydantic import Field

from rpo_framework import hookimpl
from rpo_framework.skills_base import PalmSkillSettings, PlanarPalmSkill


class PushSettings(PalmSkillSettings):
    press_depth: float = Field(0.002, description="m pressed into the face: the palm only touches it")
    press_through_compliance: bool = Field(False, description="press past the wrist compliance's travel first "
                                                              "(off: pressing a free object just moves it)")


class _Push(PlanarPalmSkill):
    default_preconditions = ["on_surface"]
    Settings = PushSettings


class PushRight(_Push):
    """Push with the right palm."""

    name = "push_right"
    arms = ("right",)


class PushLeft(_Push):
    """Push with the left palm."""

    name = "push_left"
    arms = ("left",)


@hookimpl
def rpo_register_skills():
    return [PushRight, PushLeft]
