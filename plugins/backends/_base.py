"""The backend template: what both simulator backends do the same way, written once.

:class:`SceneBackend` is a :class:`~rpo_framework.interfaces.Backend` whose template
methods hold the loops that do not depend on the simulator: building a scene (worlds,
drives, home, settling, the start snapshot), :meth:`~SceneBackend.execute` (the
time-parametrised tracking of a trajectory, then holding its last waypoint),
:meth:`~SceneBackend.step`, settling, teleporting the arms, snapshots and their checks,
and the name checks of :meth:`~SceneBackend.contacts`. A simulator backend supplies the
physics hooks, each a few lines:

* ``_build_worlds(task)`` -- create the physics world ``self._phys`` and its query twin
  ``self._kin`` for ``task`` and the robot ``self._robot`` (``close()`` has released any
  earlier ones);
* ``_init_drives()`` -- the arm joint controllers and the palm compliance of the physics world;
* ``_command(q, qd=None)`` -- arm joint position targets ``(14,)`` and feed-forward
  velocities (``None``: zero);
* ``_physics_step()`` -- advance the physics world by ``time_step``;
* ``_teleport_arms(q)`` -- the arms at ``q`` ``(14,)`` at rest, the palm compliance at 0;
* ``_object_velocity()`` -- the object's linear and angular velocity (settling);
* ``_save_state()`` / ``_load_state(state)`` -- the physics world's full state;
* ``_count_contacts(a, b)`` -- contact points between two named entities after the last
  physics step;
* ``_contact_force(a, b)`` -- their summed normal force (N) over the last physics step;
* ``_pacer()`` -- what to call after each physics step of ``execute`` and ``step``; by
  default nothing (a viewer paces to real time);

and the :class:`~rpo_framework.interfaces.Backend` methods that are its own
(``robot_configuration``, ``observe``, ``render``, ``close``). Its physics world has
``object_pose()``, ``set_object_pose(T)``, ``entities`` (collision name -> its parts) and
``serial`` (a number no other world of the process has).

:class:`SceneRobot` is the same for the query side: the loop of a robot collision query
over the simulator's penetrating contacts, the simulator giving the contacts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterator

import numpy as np

from rpo_framework.errors import RpoError
from rpo_framework.geometry import invert, pose_error
from rpo_framework.interfaces import Backend, ExecutionResult, JointTrajectory
from rpo_framework.robot import robot_config

from ._common import (
    SETTLE_ANG,
    SETTLE_LIMIT_S,
    SETTLE_LIN,
    SETTLE_MAX_S,
    SETTLE_MIN_S,
    SETTLE_TOL,
    TRACK_TOL,
    ChainRobot,
    check_trajectory,
    execution_targets,
    robot_pair,
)


@dataclass
class Snapshot:
    """A saved physics state (what the backend's ``_save_state`` returned) and the joint
    targets held at the time."""

    state: Any
    targets: np.ndarray
    owner: int  # id() of the backend that made it
    world: int  # serial of its physics world


class SceneRobot(ChainRobot):
    """A :class:`~rpo_plugins.backends._common.ChainRobot` whose collision query
    (``_contacts``) is the shared loop over the query world's penetrating contacts; a
    backend's robot gives them with ``_penetrations()``: the entity names (or ``None``) of
    each contact deeper than ``COLLISION_TOLERANCE``, at the configuration just set."""

    def _penetrations(self) -> Iterator[tuple[str | None, str | None]]:
        raise NotImplementedError

    def _contacts(self, allowed: frozenset, check_object: bool, first_only: bool) -> list[tuple[str, str]]:
        found: list[tuple[str, str]] = []
        for a, b in self._penetrations():
            pair = robot_pair(a, b, allowed, check_object)
            if pair is None:
                continue
            found.append(pair)
            if first_only:
                break
        return found


class SceneBackend(Backend):
    """What the shipped backends share on top of :class:`~rpo_framework.interfaces.Backend`
    (see the module notes): a physics world ``self._phys`` (``None`` until
    ``build_scene``), the robot ``self._robot``, the task ``self._task``, the start snapshot
    ``self._start``, the joint targets being held ``self._targets`` and the seeded
    generators ``_obs_rng`` / ``_plan_rng``."""

    _phys: Any = None

    def __init__(self, time_step: float, gui: bool):
        self.gui = bool(gui)
        self.time_step = float(time_step)
        self._task: Any = None
        self._phys = None
        self._kin: Any = None
        self._robot: Any = None
        self._start: Snapshot | None = None
        self._targets = np.zeros(14)
        self._obs_rng = np.random.default_rng(0)
        self._plan_rng = np.random.default_rng(0)
        cfg = robot_config()
        self._arm_force = float(cfg["arm_control"]["max_force"])
        self._comp_force = float(cfg["compliance"]["max_force_N"])

    # ------------------------------------------------------------------ hooks

    def _build_worlds(self, task: Any) -> None:
        raise NotImplementedError

    def _init_drives(self) -> None:
        raise NotImplementedError

    def _command(self, q: Any, qd: Any = None) -> None:
        raise NotImplementedError

    def _physics_step(self) -> None:
        raise NotImplementedError

    def _teleport_arms(self, q: np.ndarray) -> None:
        raise NotImplementedError

    def _object_velocity(self) -> tuple[Any, Any]:
        raise NotImplementedError

    def _save_state(self) -> Any:
        raise NotImplementedError

    def _load_state(self, state: Any) -> None:
        raise NotImplementedError

    def _count_contacts(self, a: str, b: str) -> int:
        raise NotImplementedError

    def _contact_force(self, a: str, b: str) -> float:
        raise NotImplementedError

    def _pacer(self) -> Callable[[], None]:
        """What to call after each physics step of an execution. By default nothing."""
        return lambda: None

    # ------------------------------------------------------------------ scene

    def _require(self) -> Any:
        if self._phys is None:
            raise RpoError(f"{self.name} backend: build_scene(task) must be called first")
        return self._phys

    def build_scene(self, task: Any) -> None:
        """Create the robot (home), the task's surfaces and object, let the object settle,
        and remember that state as the scene's start (:meth:`reset`)."""
        self.close()
        self._task = task
        self._build_worlds(task)
        self._init_drives()
        self.set_robot_configuration(self._robot.home())
        self._settle()
        self._start = self.snapshot()
        self.reset(task.planner.seed)

    def _settle(self) -> None:
        """Step until the object rests: at least ``SETTLE_MIN_S``, at most ``SETTLE_LIMIT_S``."""
        steps_min = int(round(SETTLE_MIN_S / self.time_step))
        steps_max = int(round(SETTLE_LIMIT_S / self.time_step))
        physics_step = self._physics_step
        for k in range(steps_max):
            physics_step()
            if k >= steps_min:
                lin, ang = self._object_velocity()
                if np.linalg.norm(lin) < SETTLE_LIN and np.linalg.norm(ang) < SETTLE_ANG:
                    break

    def reset(self, seed: int | None = None) -> None:
        """Back to the scene's start state; ``seed`` (default: the task's planner seed)
        re-seeds the camera noise, downsampling and transit-planning generators."""
        self._require()
        self.restore(self._start)
        seed = int(self._task.planner.seed if seed is None else seed)
        self._obs_rng = np.random.default_rng([seed, 0])
        self._plan_rng = np.random.default_rng([seed, 1])

    @property
    def robot(self) -> Any:
        self._require()
        return self._robot

    def surfaces(self) -> dict[str, Any]:
        self._require()
        return {s.name: s for s in self._task.surfaces}

    # ------------------------------------------------------------------ state

    def object_pose(self) -> np.ndarray:
        return self._require().object_pose()

    def set_object_pose(self, T: np.ndarray) -> None:
        """Teleport the object (scene setup and tests only; skills move it by contact)."""
        self._require().set_object_pose(T)

    def set_robot_configuration(self, q: np.ndarray) -> None:
        """Teleport the arms to ``q`` (14,) at rest, palms relaxed, and hold ``q``."""
        self._require()
        q = np.asarray(q, float).reshape(14)
        self._teleport_arms(q)
        self._targets = q.copy()
        self._command(q)

    def snapshot(self) -> Snapshot:
        """The full physics state plus the joint targets being held."""
        w = self._require()
        return Snapshot(self._save_state(), self._targets.copy(), id(self), w.serial)

    def restore(self, snapshot: Snapshot) -> None:
        w = self._require()
        if not isinstance(snapshot, Snapshot) or snapshot.owner != id(self) or snapshot.world != w.serial:
            raise ValueError("restore() needs a snapshot taken by this backend since its last build_scene()")
        self._load_state(snapshot.state)
        self._targets = snapshot.targets.copy()
        self._command(self._targets)

    # ------------------------------------------------------------------ physics

    def step(self, seconds: float) -> None:
        """Simulate ``seconds`` holding the current joint targets (in real time in a viewer)."""
        self._require()
        pace = self._pacer()
        listen = self.physics_listener
        physics_step = self._physics_step
        for _ in range(int(round(max(0.0, seconds) / self.time_step))):
            physics_step()
            pace()
            if listen is not None:
                listen(self.time_step)

    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        """Track ``trajectory`` under position control at the physics rate.

        Waypoints are interpolated linearly (targets and feed-forward velocities at every
        physics step); a trajectory that does not start at the current configuration is
        preceded by a straight approach at ``APPROACH_SPEED``. After the last waypoint the
        target is held until the joints are within ``SETTLE_TOL`` (at most
        ``SETTLE_MAX_S``). The object moves only through contact. ``ok`` is false when the
        arms end more than ``TRACK_TOL`` rad off the final waypoint. In a viewer the steps
        are paced to real time.
        """
        self._require()
        pace = self._pacer()
        q, dt = check_trajectory(trajectory)
        before = self.object_pose()
        targets, vel, q = execution_targets(q, dt, self.robot_configuration(), self.time_step)
        n = len(targets)
        physics_step, command = self._physics_step, self._command
        listen, h = self.physics_listener, self.time_step
        for k in range(n):
            command(targets[k], vel[k])
            physics_step()
            pace()
            if listen is not None:
                listen(h)
        self._targets = q[-1].copy()
        command(self._targets)
        err = float(np.max(np.abs(self.robot_configuration() - self._targets)))
        err_end_of_motion = err
        for _ in range(int(round(SETTLE_MAX_S / self.time_step))):
            if err < SETTLE_TOL:
                break
            physics_step()
            pace()
            if listen is not None:
                listen(h)
            err = float(np.max(np.abs(self.robot_configuration() - self._targets)))
        after = self.object_pose()
        ok = err < TRACK_TOL and bool(np.all(np.isfinite(after)))
        achieved = after @ invert(before)
        cm, deg = pose_error(before, after)
        return ExecutionResult(
            ok=ok, object_pose_before=before, object_pose_after=after, achieved_T_o=achieved,
            reason="" if ok else f"the arms ended {err:.3f} rad from the final waypoint",
            info={"final_joint_error": err, "joint_error_at_end_of_motion": err_end_of_motion,
                  "duration_s": n * self.time_step, "object_moved_cm": cm, "object_rotated_deg": deg,
                  "label": trajectory.label})

    def _check_names(self, *names: str) -> None:
        w = self._require()
        for n in names:
            if n not in w.entities:
                raise RpoError(f"unknown body name {n!r}; names: {', '.join(sorted(w.entities))}")

    def contacts(self, a: str, b: str) -> int:
        """Contact points (touching or penetrating, within 1 mm) between entities ``a`` and
        ``b`` after the last physics step; names as in ``Robot.in_collision``."""
        self._check_names(a, b)
        return self._count_contacts(a, b)

    def contact_force(self, a: str, b: str) -> float:
        """Summed normal force (N) between entities ``a`` and ``b`` over the last physics
        step; names as in ``Robot.in_collision``."""
        self._check_names(a, b)
        return self._contact_force(a, b)
