"""Transit: moving the robot between two configurations without touching anything.

The "connecting" stage of a skill's execution (in MoveIt Task Constructor's terms): from
wherever the robot is to the skill's pre-contact configuration, and back home after the
release. :class:`Transit` plans it first (:meth:`Transit.plan`) and then runs it
(:meth:`Transit.move`):

* all moving arms at once along the straight joint line when it is collision-free;
* otherwise one arm at a time, in an order whose intermediate configuration is free (the
  given order first, then the reverse), each arm along its straight line or an OMPL plan
  from ``robot.plan_transit`` (:attr:`TransitSettings.attempts` tries), if need be through a
  via configuration with the palm backed off along its normal and raised near one end (where
  the palm is close to the object and a planner's coarse check can let a grazing path
  through).

Every path is re-checked at :attr:`TransitSettings.check_step` before it runs (planners
check at a coarser resolution). The paths are run with ``backend.execute`` at
:attr:`TransitSettings.speed` (the fastest joint), waypoints ``dt`` apart.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..interfaces import Backend, JointTrajectory, Robot
from ..robot import along_normal
from .ompl_planner import interpolate_path


@dataclass(frozen=True)
class TransitSettings:
    """How transits are planned and run (the palm skills' ``transit_*`` settings).

    Attributes:
        speed: rad/s of the fastest joint while moving (``transit_speed``).
        timeout: s for one OMPL plan (``transit_timeout``).
        attempts: OMPL plans tried per leg before it fails (``transit_attempts``).
        check_step: rad between the collision checks every path passes before it runs
            (``transit_check_step``).
        via_back: m the palm backs off along its normal at a via configuration
            (``transit_via_back``) ...
        via_up: ... and m it is raised (``transit_via_up``).
        dt: s between the waypoints of the executed joint trajectories (``dt``).
    """

    speed: float = 1.0
    timeout: float = 2.0
    attempts: int = 3
    check_step: float = 0.01
    via_back: float = 0.06
    via_up: float = 0.06
    dt: float = 0.02


#: A planned transit: ``(arm, path)`` legs run in order; ``arm`` is ``None`` for the one leg
#: that moves every arm at once along the straight joint line.
TransitPlan = list[tuple[str | None, np.ndarray]]


class Transit:
    """Plans and runs collision-free moves between configurations (see the module notes).

    Args:
        settings: the :class:`TransitSettings`.
        name: prefix of the executed trajectories' labels (the skill's name:
            ``"pull_right:transit"``, ``"pull_right:retract_left"``).
    """

    def __init__(self, settings: TransitSettings = TransitSettings(), name: str = "transit"):
        self.settings = settings
        self.name = name

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, {self.settings})"

    # ------------------------------------------------------------------ planning

    def plan(self, robot: Robot, q_from: np.ndarray, q_to: np.ndarray) -> TransitPlan | str:
        """The legs from ``q_from`` to ``q_to`` (empty when no arm moves), or the reason
        why there is no collision-free transit."""
        fine = self.settings.check_step
        moving = [a for a in robot.arms
                  if np.max(np.abs(q_to[robot.arm_slice(a)] - q_from[robot.arm_slice(a)])) > 1e-3]
        if not moving:
            return []
        if not robot.path_in_collision(np.stack([q_from, q_to]), max_step=fine):
            return [(None, np.stack([q_from, q_to]))]
        orders = [moving] if len(moving) == 1 else [moving, moving[::-1]]
        for order in orders:
            q = q_from.copy()
            legs: TransitPlan = []
            for arm in order:
                q_next = q.copy()
                q_next[robot.arm_slice(arm)] = q_to[robot.arm_slice(arm)]
                leg = self.plan_leg(robot, arm, q, q_next)
                if leg is None:
                    break
                legs.append((arm, leg))
                q = q_next
            else:
                return legs
        return f"no collision-free path for the {' and '.join(moving)} arm" + ("s" if len(moving) > 1 else "")

    def plan_leg(self, robot: Robot, arm: str, q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray | None:
        """A finely collision-free joint path moving ``arm`` from ``q_from`` to ``q_to``:
        the straight line, an OMPL plan, or either through a via configuration near one
        end (:meth:`via`); ``None`` when there is none."""
        if robot.in_collision(q_from) or robot.in_collision(q_to):
            return None
        path = self._leg(robot, arm, q_from, q_to)
        if path is not None:
            return path
        for near in (q_to, q_from):
            via = self.via(robot, arm, near)
            if via is None:
                continue
            a = self._leg(robot, arm, q_from, via)
            b = self._leg(robot, arm, via, q_to) if a is not None else None
            if b is not None:
                return np.vstack([a, b[1:]])
        return None

    def _leg(self, robot: Robot, arm: str, q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray | None:
        s = self.settings
        fine = s.check_step
        line = np.stack([q_from, q_to])
        if not robot.path_in_collision(line, max_step=fine):
            return line
        for _ in range(s.attempts):
            path = robot.plan_transit(arm, q_from, q_to, timeout=s.timeout)
            if path is None:
                continue
            path = np.asarray(path, float)
            # planners check at a coarse resolution: re-check finely before moving
            if not robot.path_in_collision(path, max_step=fine):
                return path
            if len(path) == 2:
                return None  # the planner's own check accepted the straight line: no other plan comes
        return None

    def via(self, robot: Robot, arm: str, q: np.ndarray) -> np.ndarray | None:
        """``q`` with ``arm``'s palm moved ``via_back`` further along its normal and
        ``via_up`` up (a collision-free configuration near ``q``), or ``None``."""
        sl = robot.arm_slice(arm)
        T = along_normal(robot.fk(arm, q[sl]), self.settings.via_back)
        T[2, 3] += self.settings.via_up
        sol = robot.ik(arm, T, q[sl])
        if sol is None:
            return None
        via = np.array(q, float)
        via[sl] = sol
        return None if robot.in_collision(via) else via

    # ------------------------------------------------------------------ execution

    def move(self, backend: Backend, q_target: np.ndarray, info: dict, label: str) -> str:
        """Move the robot from where it is to ``q_target`` without touching anything: plan
        (:meth:`plan`), then run every leg. Returns ``""`` on success (the time it took is
        ``info["phases"][label]``), else the reason, prefixed with ``label``."""
        robot = backend.robot
        q_now = np.asarray(backend.robot_configuration(), float)
        q_target = np.asarray(q_target, float)
        ts = time.perf_counter()
        legs = self.plan(robot, q_now, q_target)
        if isinstance(legs, str):
            return f"{label}: {legs}"
        if not legs:
            return ""
        for arm, path in legs:
            self.run_path(backend, path, label if arm is None else f"{label}_{arm}")
        info["phases"][label] = round(time.perf_counter() - ts, 4)
        return ""

    def run_path(self, backend: Backend, path: np.ndarray, label: str) -> None:
        """Execute the joint path ``path`` at :attr:`TransitSettings.speed`."""
        s = self.settings
        q = interpolate_path(np.asarray(path, float), s.speed * s.dt)
        backend.execute(JointTrajectory(q=q, dt=s.dt, label=f"{self.name}:{label}"))


__all__ = ["Transit", "TransitPlan", "TransitSettings"]
