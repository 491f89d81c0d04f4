"""The motion model: a skill's motion in Cartesian space, and the thresholds it is checked by.

A skill describes its motion as a :class:`CartesianMotion`: a list of :class:`MotionSegment`
(approach, press, manipulate, release, ...), each a sparse sequence of palm tip poses per
active arm, the object's world pose along it (when it moves) and the robot-object contacts
it allows. FeasibleMotion (:func:`rpo_framework.feasibility.check_motion`, with the
thresholds of :class:`FeasibilitySettings`) turns it into joint space and stores the joint
path on the segments; execution reuses it (``Feasibility.motion``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: An unordered pair of collision names that may touch, e.g. ``("palm_right", "object")``.
Pair = tuple[str, str]


@dataclass
class MotionSegment:
    """One phase of a skill's Cartesian motion.

    Attributes:
        label: phase name (``approach``, ``press``, ``manipulate``, ``release``, ...).
        palm: arm -> ``(W, 4, 4)`` world poses of the tip frame; every arm has the same
            ``W`` and waypoint ``k`` of all arms is reached at the same time. A segment's
            first waypoint equals the previous segment's last.
        object_poses: ``(W, 4, 4)`` world pose of the object at each waypoint while it
            moves with the palms, or ``None`` when it stays where it is.
        allow: robot-object (or other) contacts that may occur during the segment.
        in_contact: the palms hold the object in this segment (monitored on execution).
        free_ends: indices of waypoints that must be free of *any* contact (e.g. the
            pre-contact pose, where a transit plan starts or ends).
        check_object_clearance: the object is carried through the air here; its cloud must
            stay clear of every support surface.
        speed: Cartesian speed of the palms in this segment (m/s) on execution.
        angular_speed: rotational speed of the palms (rad/s) on execution.
        q: ``(W, 14)`` joint solution, filled by :func:`rpo_framework.feasibility.check_motion`.
    """

    label: str
    palm: dict[str, np.ndarray]
    object_poses: np.ndarray | None = None
    allow: tuple[Pair, ...] = ()
    in_contact: bool = False
    free_ends: tuple[int, ...] = ()
    check_object_clearance: bool = False
    speed: float = 0.05
    angular_speed: float = 0.6
    q: np.ndarray | None = None

    @property
    def n_waypoints(self) -> int:
        return len(next(iter(self.palm.values())))


@dataclass
class CartesianMotion:
    """Everything FeasibleMotion needs about one skill instance, and what it computed.

    Attributes:
        skill: name of the skill.
        arms: the active arms (whose palms follow ``segments``).
        q_rest: ``(14,)`` configuration of the arms that do not move (their home) and the
            default IK seed of the active ones.
        segments: the Cartesian phases in order; ``segments[start_segment]`` begins at the
            start (first-contact) configuration.
        start_segment: index of the segment whose first waypoint is the start
            configuration of stage 1 (earlier segments, e.g. the approach, are solved
            backwards from it).
        goal_index: ``(segment, waypoint)`` of the final configuration of stage 1 (end of
            the manipulation).
        object_pose: world pose of the object at the start (for collision queries).
        cloud_points: ``(N, 3)`` object points at the start (object clearance checks).
        T_o: the subgoal this motion realises; T_pc: the (refined) contact poses.
        info: free-form diagnostics.
    """

    skill: str
    arms: tuple[str, ...]
    q_rest: np.ndarray
    segments: list[MotionSegment]
    start_segment: int
    goal_index: tuple[int, int]
    object_pose: np.ndarray
    cloud_points: np.ndarray
    T_o: np.ndarray
    T_pc: dict[str, np.ndarray]
    target_surface: str | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def joint_path(self) -> np.ndarray:
        """All solved waypoints ``(W_total, 14)`` (segment boundaries not repeated)."""
        parts = []
        for i, seg in enumerate(self.segments):
            if seg.q is None:
                raise ValueError("the motion has not been solved (run feasibility.check_motion first)")
            parts.append(seg.q if i == 0 else seg.q[1:])
        return np.concatenate(parts)

    def start_configuration(self) -> np.ndarray:
        return self.segments[self.start_segment].q[0]

    def first_configuration(self) -> np.ndarray:
        return self.segments[0].q[0]

    def last_configuration(self) -> np.ndarray:
        return self.segments[-1].q[-1]


@dataclass(frozen=True)
class FeasibilitySettings:
    """Thresholds of FeasibleMotion.

    Attributes:
        max_joint_jump: largest change of any joint (rad) between consecutive waypoints;
            with waypoints ``check_step`` apart, more means the IK switched branch.
        min_manipulability: Yoshikawa measure below which a configuration counts as
            singular (units: m^3 rad^3 for the 6x7 Jacobian).
        manipulability_stride: check manipulability at every ``k``-th waypoint (and at both
            ends of each segment).
        collision_step: joint-space interpolation step (rad) for path collision checks of
            segments where the object does not move.
        surface_clearance: how far (m) a carried object's points must stay from any
            support surface.
        joint_limit_margin: keep joints this far (rad) inside their limits.
        fd_step: finite-difference step (rad) of the numerical Jacobian.
        start_attempts: how many start configurations (distinct IK solutions, best first)
            stage 2 tries the whole path from before it gives up.
        segment_retries: when tracking a segment fails, how many IK solutions at its far
            end it is tracked towards again.
        layer_width: when that fails too, the segment is searched through layers of IK
            solutions (``feasibility._track_layers``) keeping this many per waypoint (0: no search).
        layer_global: global IK solutions added to each layer of that search.
        layer_starts: when tracking fails from all ``start_attempts`` start
            configurations, the layered search runs from the first this many of them.
    """

    max_joint_jump: float = 0.6
    min_manipulability: float = 2e-4
    manipulability_stride: int = 1
    collision_step: float = 0.05
    surface_clearance: float = 0.003
    joint_limit_margin: float = 1e-3
    fd_step: float = 1e-4
    start_attempts: int = 8
    segment_retries: int = 2
    layer_width: int = 8
    layer_global: int = 6
    layer_starts: int = 3


__all__ = ["CartesianMotion", "FeasibilitySettings", "MotionSegment", "Pair"]
