"""``lift_turn``: both palms squeeze the object, lift it, turn it about the vertical and set
it down again — a planar (SE(2)) subgoal reached without sliding the object on the table.

It is built on rpo's own palm-skill machinery: ``LiftPalmSkill`` already knows how to
approach, press, lift, carry, place, release and retract, how to check FeasibleMotion in
two stages and how to execute in physics. A skill only says which arms it uses, what kind
of subgoal it takes, which preconditions apply by default, its settings, and the object's
keyframes between the identity and ``T_o``.

Settings (:class:`LiftTurnSettings`): those of rpo's lifting skills, with a lower
``lift_height`` (3 cm) and ``max_turn_deg`` (90).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from rpo_framework.skills_base import LiftPalmSkill, LiftSkillSettings, planar_about


class LiftTurnSettings(LiftSkillSettings):
    lift_height: float = Field(0.03, description="m the carrying height is above the higher of start and goal")
    max_turn_deg: float = Field(90.0, description="largest turn about the vertical, deg")


class LiftTurn(LiftPalmSkill):
    """Lift the object with both palms, turn it by at most ``max_turn_deg`` and put it down."""

    name = "lift_turn"
    arms = ("left", "right")
    subgoal_space = "SE2"
    default_preconditions = ["reorient_region"]
    Settings = LiftTurnSettings

    def object_keyframes(self, T_o, cloud, backend):
        turn = np.degrees(abs(np.arctan2(T_o[1, 0], T_o[0, 0])))
        if turn > self.settings["max_turn_deg"]:
            return f"turn of {turn:.0f} deg is more than max_turn_deg ({self.settings['max_turn_deg']:.0f})"
        if np.degrees(np.arccos(np.clip(T_o[2, 2], -1.0, 1.0))) > 5.0:
            return "lift_turn takes planar subgoals only"
        # the lift/carry/place keyframes of LiftPalmSkill, for the planar part of T_o
        return super().object_keyframes(planar_about(T_o, cloud.points.mean(axis=0)), cloud, backend)
