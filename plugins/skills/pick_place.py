"""Pick-and-place: both palms squeeze two antipodal faces, lift the object, move it and
place it (an SE(3) subgoal, e.g. onto another surface named by ``params.target_surface``).

Same phases as grasp-reorient (approach, press through the compliance plus 0.5 mm, lift,
carry, place, release); the carry usually keeps the face that is down and may turn the
object about the vertical. The carried object's points must stay clear of every support
surface between start and goal.

``params.T_pc`` holds ``"left"`` and ``"right"`` (left palm on the face towards +y, palms
facing each other, fronts pointing down-ish).

Settings (:class:`PickPlaceSettings`): those of every palm skill and of the lifting skills
(:class:`~rpo_framework.skills_base.LiftSkillSettings`), with ``press_depth`` 0.5 mm.
"""

from __future__ import annotations

from pydantic import Field

from rpo_framework import hookimpl
from rpo_framework.skills_base import LiftPalmSkill, LiftSkillSettings


class PickPlaceSettings(LiftSkillSettings):
    press_depth: float = Field(0.0005, description="m pressed into the object beyond the compliance travel")


class PickPlace(LiftPalmSkill):
    """Bimanual pick, carry and place."""

    name = "pick_place"
    arms = ("left", "right")
    default_preconditions: list[str] = []
    Settings = PickPlaceSettings


@hookimpl
def rpo_register_skills():
    return [PickPlace]
