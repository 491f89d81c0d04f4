"""Simulator-independent parts of the backends (numpy and numba; no simulator is imported).

Both simulator backends (:mod:`~rpo_plugins.backends.pybullet_backend`,
:mod:`~rpo_plugins.backends.sapien_backend`) build on this module:

* :class:`ChainRobot`, the part of a :class:`~rpo_framework.interfaces.Robot` that needs no
  simulator: the ``object_at`` override, collision reports over a joint path and OMPL
  transit planning, on top of the IK and Jacobians of the arm chains
  (:class:`~rpo_framework.kinematics.ChainKinematics`). A backend
  provides FK, teleporting its query copy of the robot (``_set_q``), mirroring the object
  (``_sync_object``) and the raw contacts at the current configuration (``_contacts``,
  filtered with :func:`robot_pair`);
* the time parametrisation of :meth:`Backend.execute` (:func:`execution_targets`), the
  geometry of raised box surfaces and their legs (:func:`box_surface_geometry`) and the
  object's centre of mass (:func:`object_com`).

The backend template (scene building, execution, settling, snapshots) is in
:mod:`~rpo_plugins.backends._base`. The robot description (URDF text, facts) is
:mod:`rpo_framework.robot`, its kinematics :mod:`rpo_framework.kinematics`; the camera models, depth-to-point conversion, noise and
fusion are in :mod:`rpo_framework.perception`; OMPL planning is in :mod:`rpo_framework.motion`.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from typing import Any, Iterator, Sequence

import numpy as np

from rpo_framework.geometry import make_transform, matrix_to_quat, rpy_to_matrix
from rpo_framework.interfaces import CollisionReport
from rpo_framework.kinematics import ChainKinematics
from rpo_framework.motion import interpolate_path, plan_joint_path
from rpo_framework.scene import TABLE_TOP_Z, Bottle, MeshShape

ARM_NAMES = ("left", "right")
#: Penetration depth (metres) beyond which two shapes count as colliding; exact touching
#: (and numerical noise around it) does not.
COLLISION_TOLERANCE = 1e-4
#: Joint speed (rad/s) of the approach segment ``execute`` adds when a trajectory does not
#: start at the robot's current configuration.
APPROACH_SPEED = 1.0
#: ``execute`` keeps holding the final waypoint until every arm joint is this close (rad)...
SETTLE_TOL = 2e-3
#: ... or this long (s) has passed; ``ok`` requires the final error under TRACK_TOL.
SETTLE_MAX_S = 0.5
TRACK_TOL = 0.02
#: Settling of the object when a scene is built: at least / at most this long (s), and
#: until its speed is below these (m/s, rad/s).
SETTLE_MIN_S, SETTLE_LIMIT_S = 0.25, 2.0
SETTLE_LIN, SETTLE_ANG = 2e-3, 2e-2
#: Legs of raised box surfaces: side length (m) and inset from the top's edge (m).
LEG_SIZE, LEG_INSET = 0.02, 0.01



# --------------------------------------------------------------------------------- robot


def robot_pair(a: str | None, b: str | None, allowed: frozenset, check_object: bool) -> tuple[str, str] | None:
    """The sorted name pair of a penetrating contact between entities ``a`` and ``b`` if
    it counts as a robot collision, else ``None``: one side must be an arm or palm,
    ``check_object=False`` ignores the object, and ``allowed`` pairs may touch."""
    if a is None or b is None:
        return None
    if not (a.startswith(("arm_", "palm_")) or b.startswith(("arm_", "palm_"))):
        return None  # not a robot collision (object on the table, body vs surfaces)
    if not check_object and (a == "object" or b == "object"):
        return None
    if frozenset((a, b)) in allowed:
        return None
    return (a, b) if a <= b else (b, a)


class ChainRobot(ChainKinematics):
    """The simulator-independent part of a backend's :class:`~rpo_framework.interfaces.Robot`.

    IK is :class:`~rpo_framework.kinematics.ChainKinematics`' (an ``ArmChain`` per arm,
    shared by every backend in the process), verified by the backend's own :meth:`fk`.
    Collision queries go through four hooks a backend
    implements on its query copy of the scene:

    * ``fk(arm, q_arm)`` - world pose of the tip frame;
    * ``_set_q(q)`` - put the query robot at the configuration ``q`` (14,);
    * ``_sync_object()`` - put the query object where the physics object is, or at the
      ``object_at`` override (``self._object_override``) when one is set;
    * ``_contacts(allowed, check_object, first_only)`` - the robot collisions (name pairs
      from :func:`robot_pair`) at the current query configuration.

    ``self._backend._plan_rng`` seeds transit planning (the backend's ``reset(seed)``).
    """

    def __init__(self, backend: Any, lower: np.ndarray, upper: np.ndarray):
        super().__init__(lower, upper)
        self._backend = backend
        self._object_override: np.ndarray | None = None

    # ------------------------------------------------------------------ hooks

    def _set_q(self, q: np.ndarray) -> None:
        raise NotImplementedError

    def _sync_object(self) -> None:
        raise NotImplementedError

    def _contacts(self, allowed: frozenset, check_object: bool, first_only: bool) -> list[tuple[str, str]]:
        raise NotImplementedError

    # ------------------------------------------------------------------ collisions

    @contextmanager
    def object_at(self, T: np.ndarray) -> Iterator[None]:
        """Within the block, collision queries see the object at world pose ``T`` (e.g. a
        predicted pose after a skill) instead of its simulated pose."""
        prev = self._object_override
        self._object_override = np.asarray(T, float).copy()
        try:
            yield
        finally:
            self._object_override = prev

    @staticmethod
    def _allowed(allow: Sequence[tuple[str, str]]) -> frozenset:
        return frozenset(frozenset(p) for p in allow)

    def in_collision(self, q: np.ndarray, allow: Sequence[tuple[str, str]] = (),
                     check_object: bool = True) -> CollisionReport:
        """Collisions at ``q`` (14,): arms and palms against the table, surfaces, object,
        robot body and each other. ``allow`` lists unordered name pairs that may touch."""
        self._sync_object()
        self._set_q(q)
        pairs = self._contacts(self._allowed(allow), check_object, first_only=False)
        pairs = sorted(set(pairs))
        return CollisionReport(bool(pairs), pairs)

    def _collides(self, q: np.ndarray, allowed: frozenset, check_object: bool) -> list[tuple[str, str]]:
        self._set_q(q)
        return self._contacts(allowed, check_object, first_only=True)

    def path_in_collision(self, path: np.ndarray, allow: Sequence[tuple[str, str]] = (),
                          check_object: bool = True, max_step: float = 0.05) -> CollisionReport:
        """Check ``path`` (T, 14) at waypoints interpolated at most ``max_step`` rad apart
        per joint; reports the pairs at the first colliding configuration."""
        path = np.atleast_2d(np.asarray(path, float))
        if path.ndim != 2 or path.shape[1] != 14 or not np.all(np.isfinite(path)):
            raise ValueError(f"a joint path has shape (T, 14) and finite values, got shape {path.shape}")
        self._sync_object()
        allowed = self._allowed(allow)
        for q in interpolate_path(path, max_step):
            pairs = self._collides(q, allowed, check_object)
            if pairs:
                return self.in_collision(q, allow, check_object)
        return CollisionReport(False, [])

    def plan_transit(self, arm: str, q_start: np.ndarray, q_goal: np.ndarray, timeout: float = 2.0,
                     check_object: bool = True, *, allow: Sequence[tuple[str, str]] = (),
                     seed: int | None = None, simplify: bool = True) -> np.ndarray | None:
        """Collision-free path (T, 14) moving only ``arm`` from ``q_start`` to ``q_goal``.

        The other arm stays at its values in ``q_start`` (``q_goal``'s must match them).
        Tries the straight joint-space line first, then OMPL RRTConnect + simplification
        seeded from the backend's planning generator (``reset(seed)``) unless ``seed`` is
        given. The result passes :meth:`path_in_collision` at 0.05 rad; ``None`` if the
        endpoints collide or nothing is found within ``timeout`` seconds.
        """
        self._check_arm(arm)
        q_start = np.asarray(q_start, float).reshape(14)
        q_goal = np.asarray(q_goal, float).reshape(14)
        sl = self.arm_slice(arm)
        other = slice(7, 14) if arm == "left" else slice(0, 7)
        if not np.allclose(q_start[other], q_goal[other], atol=1e-9):
            raise ValueError(f"plan_transit({arm!r}): the other arm must not move between q_start and q_goal")
        self._sync_object()
        allowed = self._allowed(allow)
        base = q_start.copy()
        if not self.path_in_collision(np.stack([q_start, q_goal]), allow, check_object):
            return np.stack([q_start, q_goal])

        def valid(q7: np.ndarray) -> bool:
            base[sl] = q7
            return not self._collides(base, allowed, check_object)

        if seed is None:
            seed = int(self._backend._plan_rng.integers(0, 2**31 - 1))
        sub = plan_joint_path(valid, q_start[sl], q_goal[sl], self._lower[sl], self._upper[sl],
                              timeout=timeout, seed=seed, simplify=simplify)
        if sub is None:
            return None
        path = np.repeat(q_start[None], len(sub), axis=0)
        path[:, sl] = sub
        if self.path_in_collision(path, allow, check_object):
            return None
        return path


# ---------------------------------------------------------------------------- execution


def execution_targets(q: np.ndarray, dt: float, q_now: np.ndarray,
                      time_step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-physics-step joint targets and feed-forward velocities of a trajectory.

    ``q`` (T, 14) waypoints ``dt`` apart are interpolated linearly at every ``time_step``;
    a trajectory that does not start at ``q_now`` is preceded by a straight approach at
    ``APPROACH_SPEED``. Returns ``(targets, velocities, waypoints)``: ``(n, 14)`` twice,
    ``n`` steps, and the waypoints actually tracked (with the approach start).
    """
    times = np.arange(len(q)) * dt
    gap = float(np.max(np.abs(q[0] - q_now)))
    if gap > 1e-3:
        lead = gap / APPROACH_SPEED
        q = np.vstack([q_now, q])
        times = np.concatenate([[0.0], times + lead])
    total = float(times[-1])
    n = max(1, int(math.ceil(total / time_step - 1e-9)))
    ts = np.minimum(np.arange(1, n + 1) * time_step, total)
    targets = np.stack([np.interp(ts, times, q[:, k]) for k in range(14)], axis=1) if len(q) > 1 \
        else np.repeat(q[-1:], n, axis=0)
    if len(q) > 1:
        seg = np.clip(np.searchsorted(times, ts, side="left") - 1, 0, len(q) - 2)
        vel = (q[seg + 1] - q[seg]) / np.maximum(np.diff(times)[seg], 1e-12)[:, None]
    else:
        vel = np.zeros_like(targets)
    return targets, vel, q


def check_trajectory(trajectory: Any) -> tuple[np.ndarray, float]:
    """The waypoints ``(T, 14)`` and ``dt`` of a JointTrajectory, or ``ValueError``."""
    q = np.asarray(trajectory.q, float)
    if q.ndim != 2 or q.shape[1] != 14 or len(q) == 0 or not np.all(np.isfinite(q)):
        raise ValueError(f"a JointTrajectory needs finite q of shape (T, 14), got {q.shape}")
    dt = float(trajectory.dt)
    if not dt > 0:
        raise ValueError("JointTrajectory.dt must be positive")
    return q, dt


# ------------------------------------------------------------------------------ geometry


def box_surface_geometry(s: Any) -> tuple[np.ndarray, list[float], list[tuple[list[float], list[float]]]]:
    """A raised box surface of the task: the world pose of its top face's centre (4x4,
    yawed), the top slab's half extents and its legs as ``(offset from the top-face centre
    in the surface frame, half extents)`` (none when ``legs`` is off or it sits on the table)."""
    sx, sy, th = s.size
    T = make_transform(rpy_to_matrix([0.0, 0.0, math.radians(s.yaw_deg)]), np.asarray(s.top, float))
    legs: list[tuple[list[float], list[float]]] = []
    bottom = float(s.top[2]) - th
    if s.legs and bottom > TABLE_TOP_Z + 1e-3:
        h = bottom - TABLE_TOP_Z
        hx, hy = sx / 2 - LEG_INSET - LEG_SIZE / 2, sy / 2 - LEG_INSET - LEG_SIZE / 2
        he = [LEG_SIZE / 2, LEG_SIZE / 2, h / 2]
        legs = [([ox, oy, -th - h / 2], he) for ox in (-hx, hx) for oy in (-hy, hy)]
    return T, [sx / 2, sy / 2, th / 2], legs


def object_com(spec: Any) -> np.ndarray:
    """Centre of mass of the task's object in its body frame (0 for primitives, the mesh's
    volume centroid for meshes and bottles, its bounding-box centre when not watertight)."""
    if isinstance(spec.shape, (Bottle, MeshShape)):
        mesh = spec.mesh
        return np.asarray(mesh.center_mass if mesh.is_volume else mesh.bounds.mean(axis=0), float)
    return np.zeros(3)


def pose_to_pq(T: np.ndarray) -> tuple[list[float], list[float]]:
    """Position and quaternion (x, y, z, w) of a 4x4 pose."""
    T = np.asarray(T, float)
    return T[:3, 3].tolist(), matrix_to_quat(T[:3, :3]).tolist()

