"""Pick-and-place: both palms squeeze two antipodal faces, lift the object, move it and
place it (an SE(3) subgoal, e.g. onto another surface named by ``params.target_surface``).

Same phases as grasp-reorient (approach, press through the compliance plus 0.5 mm, lift,
carry, place, release); the carry usually keeps the face that is down and may turn the
object about the vertical. The carried object's points must stay clear of every support
surface between start and goal.

``params.T_pc`` holds ``"left"`` and ``"right"`` (left palm on the face towards +y, palms
facing each other, fronts pointing down-ish).
"""

from __future__ import annotations

from rpo_framework import hookimpl
from rpo_framework.skills_base import LiftPalmSkill


class PickPlace(LiftPalmSkill):
    """Bimanual pick, carry and place."""

    name = "pick_place"
    arms = ("left", "right")
    default_preconditions: list[str] = []
    SETTINGS = {**LiftPalmSkill.SETTINGS, "press_depth": 0.0005}


@hookimpl
def rpo_register_skills():
    return [PickPlace]
