"""Grasp-reorient: both palms squeeze two antipodal faces, lift the object, rotate it and
put it down on a different face (an SE(3) subgoal between stable poses).

The palms approach along their normals and press through the wrist compliance and
``press_depth`` (0.5 mm) beyond it: an opposing pair of normal forces that hold the object
by friction (the gel pad is 2.7 mm thick; pressing much deeper makes the pad's box contacts
squeeze the object out sideways). They lift it ``lift_height`` above the higher of its start
and goal, carry it while rotating about its centroid (the carrying height grows until the
rotating object clears its support by ``carry_clearance``), lower it onto its goal pose and
let go.

``params.T_pc`` holds ``"left"`` and ``"right"``: the left palm on the face whose outward
normal points to the robot's left (+y), the right palm on the antipodal face, placed so
that the palms clear the surface at both ends (the samplers draw each palm's in-plane
angle over the full circle and keep those that do). Which of those the arms can carry
through the turn (wrist limits and singularities) FeasibleMotion decides:
``benchmarks/skills.py`` gives the feasible share of the oracle's proposals and
``benchmarks/feasibility_map.py`` which face-down transitions one grasp-reorient can do.

Settings (:class:`GraspReorientSettings`): those of every palm skill and of the lifting
skills (:class:`~rpo_framework.skills_base.LiftSkillSettings`), with ``press_depth`` 0.5 mm.
"""

from __future__ import annotations

from pydantic import Field

from rpo_framework import hookimpl
from rpo_framework.skills_base import LiftPalmSkill, LiftSkillSettings


class GraspReorientSettings(LiftSkillSettings):
    press_depth: float = Field(0.0005, description="m pressed into the object beyond the compliance travel (the "
                                                   "gel pad is 2.7 mm thick: deeper squeezes the object out)")


class GraspReorient(LiftPalmSkill):
    """Bimanual grasp, lift, rotate and place."""

    name = "grasp_reorient"
    arms = ("left", "right")
    default_preconditions = ["reorient_region"]
    Settings = GraspReorientSettings


@hookimpl
def rpo_register_skills():
    return [GraspReorient]
