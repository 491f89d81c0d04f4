"""Simulator-independent parts of the backends (numpy and numba; no simulator is imported).

Both simulator backends (:mod:`~rpo_plugins.backends.pybullet_backend`,
:mod:`~rpo_plugins.backends.sapien_backend`) build on this module:

* the robot description as text (:func:`urdf_text`, :func:`kinematic_urdf`,
  :func:`absolute_mesh_paths`);
* :class:`ArmChain`, the batched damped-least-squares IK of one arm (:func:`arm_chain`; its loop is
  compiled with numba in :mod:`~rpo_plugins.backends._ik_kernel`);
* :class:`ChainRobot`, the part of a :class:`~rpo_framework.interfaces.Robot` that needs no
  simulator: IK with restarts and collision avoidance, Jacobians, the ``object_at``
  override, collision reports over a joint path and OMPL transit planning. A backend
  provides FK, teleporting its query copy of the robot (``_set_q``), mirroring the object
  (``_sync_object``) and the raw contacts at the current configuration (``_contacts``,
  filtered with :func:`robot_pair`);
* the time parametrisation of :meth:`Backend.execute` (:func:`execution_targets`), the
  geometry of raised box surfaces and their legs (:func:`box_surface_geometry`) and the
  object's centre of mass (:func:`object_com`).

The backend template (scene building, execution, settling, snapshots) is in
:mod:`~rpo_plugins.backends._base`. The camera models, depth-to-point conversion, noise and
fusion are in :mod:`rpo_framework.perception`; OMPL planning is in :mod:`rpo_framework.motion`.
"""

from __future__ import annotations

import functools
import hashlib
import math
import re
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from importlib import resources
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from rpo_framework.geometry import make_transform, matrix_to_quat, pose_error, rpy_to_matrix
from rpo_framework.interfaces import CollisionReport, Robot
from rpo_framework.motion import interpolate_path, plan_joint_path
from rpo_framework.perception import robot_config
from rpo_framework.scene import TABLE_TOP_Z, Bottle, MeshShape

ARM_NAMES = ("left", "right")
#: Penetration depth (metres) beyond which two shapes count as colliding; exact touching
#: (and numerical noise around it) does not.
COLLISION_TOLERANCE = 1e-4
#: IK acceptance: FK of the solution within this distance (m) and angle (deg) of the target.
IK_TOL_M = 0.002
IK_TOL_DEG = 2.0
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



# ------------------------------------------------------------------- robot description


def urdf_text() -> str:
    """The project's robot description (``rpo_framework/assets/yumi_palms.urdf``) as text."""
    return resources.files("rpo_framework").joinpath("assets", robot_config()["urdf"]).read_text()


def absolute_mesh_paths(text: str) -> str:
    """The robot description with its relative mesh file names (``meshes/*.obj`` beside
    the URDF) made absolute, for a copy written elsewhere (the backends load the robot from
    a temporary directory)."""
    assets = Path(str(resources.files("rpo_framework").joinpath("assets")))

    def absolute(m: re.Match) -> str:
        path = assets / m.group(2)
        if not path.is_file():
            raise RuntimeError(f"robot description: mesh {m.group(2)!r} not found in {assets}")
        return f'{m.group(1)}"{path.as_posix()}"'

    return re.sub(r'(<mesh filename=)"(?!/|package://)([^"]+)"', absolute, text)


def kinematic_urdf(text: str) -> str:
    """The robot with its palm and gel joints fixed at 0 (a query world's copy)."""
    cfg = robot_config()["compliance"]["joints"]
    for name in [*cfg["left"], *cfg["right"]]:
        text, n = re.subn(rf'(<joint name="{name}" type=)"prismatic"', r'\1"fixed"', text)
        if n != 1:
            raise RuntimeError(f"robot description has no prismatic joint {name!r}")
    return text


# ------------------------------------------------------------------------ numerical IK


class ArmChain:
    """Numerical IK of one 7-DOF arm from the robot description's joint origins (FK,
    Jacobians and the solver's loop compiled: :mod:`~rpo_plugins.backends._ik_kernel`).

    pybullet's own ``calculateInverseKinematics`` was measured unfit here: with null-space
    limits it reached 0 of 30 known-reachable palm-down poses, without them it needs ~20
    re-solves (6 ms) and still misses a quarter. The solver runs damped least squares on
    a batch of seeds at once (forward kinematics and Jacobian for all of them in a few
    array operations), clamps to the joint limits after every step, and draws its restart
    seeds from a fixed library of configurations whose tips lie over the table, nearest to
    the target pose first. Each backend verifies the results with its simulator's own forward kinematics.
    """

    def __init__(self, urdf_text: str, joint_names: Sequence[str], tip_link: str, lower: np.ndarray,
                 upper: np.ndarray, library_seed: int = 7, library_size: int = 6000):
        joints = {}
        for j in ET.fromstring(urdf_text).findall("joint"):
            o = j.find("origin")
            xyz = [float(v) for v in o.get("xyz", "0 0 0").split()] if o is not None else [0.0] * 3
            rpy = [float(v) for v in o.get("rpy", "0 0 0").split()] if o is not None else [0.0] * 3
            ax = j.find("axis")
            joints[j.get("name")] = {"parent": j.find("parent").get("link"), "child": j.find("child").get("link"),
                                     "T": make_transform(rpy_to_matrix(rpy), xyz),
                                     "axis": [float(v) for v in ax.get("xyz").split()] if ax is not None else None}
        by_child = {v["child"]: v for v in joints.values()}
        for n in joint_names:
            if not np.allclose(joints[n]["axis"], [0, 0, 1]):
                raise RuntimeError(f"joint {n}: the IK assumes z joint axes")
        base, link = np.eye(4), joints[joint_names[0]]["parent"]
        while link in by_child:  # world -> parent of the first joint
            base = by_child[link]["T"] @ base
            link = by_child[link]["parent"]
        tip, link = np.eye(4), tip_link
        while link != joints[joint_names[-1]]["child"]:  # last arm link -> tip (palm joint at 0)
            tip = by_child[link]["T"] @ tip
            link = by_child[link]["parent"]
        self.base, self.tip = base, tip
        self.O = np.stack([joints[n]["T"] for n in joint_names])
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        rng = np.random.default_rng(library_seed)
        Q = rng.uniform(self.lower, self.upper, (library_size, 7))
        T = self.fk(Q)[0]
        p = T[:, :3, 3]
        over_table = (p[:, 0] > -0.05) & (p[:, 0] < 0.75) & (np.abs(p[:, 1]) < 0.7) & (p[:, 2] > 0.1) & (p[:, 2] < 0.7)
        self.lib_q, self.lib_p = Q[over_table], p[over_table]
        self.lib_R = T[over_table, :3, :3].reshape(-1, 9)

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Batched FK: ``q`` (B, 7) -> tip poses (B, 4, 4), joint origins and z axes (B, 7, 3)."""
        from ._ik_kernel import fk

        return fk(self.O, self.base, self.tip, np.ascontiguousarray(np.atleast_2d(q), dtype=float))

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip poses (B, 4, 4) and geometric Jacobians (B, 6, 7), world frame, linear rows
        first, for ``q`` (B, 7)."""
        from ._ik_kernel import jacobian

        return jacobian(self.O, self.base, self.tip, np.ascontiguousarray(np.atleast_2d(q), dtype=float))

    def nearest_seeds(self, T: np.ndarray, k: int) -> np.ndarray:
        """The ``k`` library configurations whose tip poses are closest to ``T``."""
        d = (np.linalg.norm(self.lib_p - T[:3, 3], axis=1)
             + 0.15 * np.linalg.norm(self.lib_R - T[:3, :3].ravel(), axis=1))
        k = min(k, len(d))
        idx = np.argpartition(d, k - 1)[:k]
        return self.lib_q[idx[np.argsort(d[idx], kind="stable")]]

    def solve(self, T: np.ndarray, seeds: np.ndarray, iters: int, patience: int = 8, lam: float = 0.005,
              tol_p: float = 1e-4, tol_r: float = 1e-3, max_step: float = 0.8) -> np.ndarray:
        """Damped least squares from every seed (B, 7) at once.

        Converged seeds (0.1 mm, 0.06 deg) stop moving; the others go on for at most
        ``patience`` iterations after the first convergence (or ``iters`` in all).
        Returns the converged configurations (K, 7) in seed order, K >= 0.
        """
        q, done = _dls(self.O, self.base, self.tip, self.lower, self.upper, np.asarray(T, float), seeds, iters,
                       patience, lam, tol_p, tol_r, max_step)
        return q[done]


#: A row of :func:`_dls` whose error (m + 0.1 m/rad) has not fallen below this fraction of
#: its best for ``STALL_ITERS`` iterations has stalled (on a joint limit, at a
#: singularity, out of reach) and stops: most failed IK solves used to run all their
#: iterations, nearly half of a grasp-reorient feasibility check.
STALL_RATIO, STALL_ITERS = 0.9, 4


def _dls(O: np.ndarray, base: np.ndarray, tip: np.ndarray, lower: np.ndarray, upper: np.ndarray, T: np.ndarray,
         seeds: np.ndarray, iters: int, patience: int, lam: float, tol_p: float, tol_r: float,
         max_step: float) -> tuple[np.ndarray, np.ndarray]:
    """Batched damped least squares (see :meth:`ArmChain.solve`) of one chain (``O``
    (7, 4, 4), ``base``/``tip`` (4, 4), limits (7,)) towards one target ``T`` (4, 4), or
    of one chain and target per row (the same with a leading axis of ``len(seeds)``).
    Returns ``q`` (B, 7) after the iterations and the mask of the rows that converged.
    Rows that stall (:data:`STALL_RATIO`) stop early. The loop is compiled
    (:mod:`~rpo_plugins.backends._ik_kernel`)."""
    from ._ik_kernel import dls

    seeds = np.ascontiguousarray(seeds, dtype=float)
    B = len(seeds)
    per_row = np.ndim(O) == 4

    def rows(a: np.ndarray) -> np.ndarray:  # one entry per chain
        return np.ascontiguousarray(a if per_row else np.asarray(a)[None], dtype=float)

    chains = np.arange(B) if per_row else np.zeros(B, np.int64)
    targets = np.arange(B) if np.ndim(T) == 3 else np.zeros(B, np.int64)
    T = np.ascontiguousarray(T if np.ndim(T) == 3 else np.asarray(T)[None], dtype=float)
    return dls(rows(O), rows(base), rows(tip), rows(lower), rows(upper), chains, T, targets, seeds, int(iters),
               int(patience), float(lam), float(tol_p), float(tol_r), float(max_step), STALL_RATIO, STALL_ITERS)


@functools.lru_cache(maxsize=None)
def arm_chain(arm: str) -> ArmChain:
    """The (immutable) IK solver of one arm, built once per process."""
    cfg = robot_config()
    names = cfg["arm_joint_order"][arm]
    text = urdf_text()
    limits = {j.get("name"): j.find("limit") for j in ET.fromstring(text).findall("joint")}
    lower = np.array([float(limits[n].get("lower")) for n in names])
    upper = np.array([float(limits[n].get("upper")) for n in names])
    return ArmChain(text, names, cfg["links"]["tip"][arm], lower, upper)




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


class ChainRobot(Robot):
    """The simulator-independent part of a backend's :class:`~rpo_framework.interfaces.Robot`.

    IK is :class:`ArmChain` (one per arm, shared by every backend in the process), verified
    by the backend's own :meth:`fk`. Collision queries go through four hooks a backend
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
        self._backend = backend
        self._lower = np.asarray(lower, float)
        self._upper = np.asarray(upper, float)
        home = robot_config()["home_configuration"]
        self._home = np.array([*home["left"], *home["right"]], float)
        self._chains = {arm: arm_chain(arm) for arm in ARM_NAMES}
        self._object_override: np.ndarray | None = None

    # ------------------------------------------------------------------ hooks

    def _set_q(self, q: np.ndarray) -> None:
        raise NotImplementedError

    def _sync_object(self) -> None:
        raise NotImplementedError

    def _contacts(self, allowed: frozenset, check_object: bool, first_only: bool) -> list[tuple[str, str]]:
        raise NotImplementedError

    # ------------------------------------------------------------------ basics

    @functools.cached_property
    def kinematics_key(self) -> tuple[str, str]:
        """Equal for every robot built from the same description and limits (FeasibleMotion
        caches its identified arm models by it)."""
        return ("rpo-urdf", hashlib.sha256((urdf_text() + repr((self._lower.tolist(), self._upper.tolist())))
                                           .encode()).hexdigest())

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self._lower.copy(), self._upper.copy()

    def home(self) -> np.ndarray:
        return self._home.copy()

    @staticmethod
    def _check_q(q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, float)
        if q.shape != (14,) or not np.all(np.isfinite(q)):
            raise ValueError(f"a configuration has 14 finite joint values (left 7, right 7), got {q!r}")
        return q

    def jacobian(self, arm: str, q_arm: np.ndarray) -> np.ndarray:
        """Geometric Jacobian (6, 7) of the tip at ``q_arm``: world frame, linear rows first."""
        self._check_arm(arm)
        return self._chains[arm].jacobian(np.asarray(q_arm, float).reshape(1, 7))[1][0]

    # ------------------------------------------------------------------ IK

    def ik(self, arm: str, T_tip: np.ndarray, seed: np.ndarray | None = None, *, restarts: int = 8,
           avoid_collisions: bool = False, q_other: np.ndarray | None = None,
           allow: Sequence[tuple[str, str]] = (), check_object: bool = True) -> np.ndarray | None:
        """Joint values (7,) putting ``yumi_tip_<arm>`` at ``T_tip``, or ``None``.

        Damped least squares (:class:`ArmChain`) from ``seed`` (default: home), so that
        consecutive cartesian waypoints seeded with the previous solution give continuous
        joint paths. If that does not converge, ``restarts`` library seeds nearest to the
        target (plus home) are solved together and the converged solution closest to the
        seed wins (``restarts=0``: only the seed). Solutions are within the joint limits
        and verified by the simulator's FK to 2 mm / 2 deg; anything else gives ``None``.

        With ``avoid_collisions`` only solutions for which :meth:`in_collision` (the other
        arm at ``q_other``, default home; ``allow``, ``check_object``) reports nothing are
        returned; otherwise collisions are not checked.
        """
        self._check_arm(arm)
        T_tip = np.asarray(T_tip, float)
        if T_tip.shape != (4, 4) or not np.all(np.isfinite(T_tip)):
            raise ValueError("ik: T_tip must be a finite 4x4 transform")
        sl = self.arm_slice(arm)
        chain = self._chains[arm]
        ref = self._home[sl] if seed is None else np.clip(np.asarray(seed, float).reshape(7), self._lower[sl],
                                                            self._upper[sl])
        if avoid_collisions:
            full = self._home.copy()
            if q_other is not None:
                other = slice(7, 14) if arm == "left" else slice(0, 7)
                full[other] = np.asarray(q_other, float).reshape(7)
        if seed is None and restarts > 0:  # home and the two library seeds nearest to the target
            near = chain.nearest_seeds(T_tip, restarts + 2)
            stages = [(np.vstack([ref, near[:2]]), 25), (near[2:], 60)]
        else:
            stages = [(ref[None], 25)]
            if restarts > 0:
                stages.append((np.vstack([chain.nearest_seeds(T_tip, restarts), self._home[sl][None]]), 60))
        for seeds, iters in stages:
            sols = chain.solve(T_tip, seeds, iters)
            for q in sols[np.argsort(np.abs(sols - ref).sum(axis=1), kind="stable")]:
                if not self._verify(arm, q, T_tip):
                    continue
                if avoid_collisions:
                    full[sl] = q
                    if self.in_collision(full, allow, check_object):
                        continue
                return q
        return None

    def ik_batch(self, arm: str, T_tip: np.ndarray, seeds: np.ndarray, iters: int = 46,
                 patience: int = 6) -> np.ndarray:
        """Damped least squares from every row of ``seeds`` (B, 7) at once; the converged
        configurations (K, 7), not verified (FeasibleMotion's global IK polishes and
        verifies each with :meth:`ik`)."""
        self._check_arm(arm)
        return self._chains[arm].solve(np.asarray(T_tip, float), seeds, iters, patience=patience)

    def ik_batch_exact(self, arm: str) -> bool:
        """Whether every configuration :meth:`ik_batch` returns is one :meth:`ik` would
        return unchanged from it as a seed (converged rows of the arm's chain, when the
        chain's FK agrees with the simulator's): FeasibleMotion's global IK then skips
        polishing them."""
        return self._chain_agrees(arm)

    def ik_local(self, poses: dict[str, np.ndarray], seeds: dict[str, np.ndarray]) -> dict[str, np.ndarray | None]:
        """``ik(arm, poses[arm], seeds[arm], restarts=0)`` for several arms in one batched
        solve (the same answers; FeasibleMotion tracks both palms of a bimanual skill with
        it, one call per waypoint)."""
        arms = list(poses)
        for arm in arms:
            self._check_arm(arm)
        O, base, tip, lo, hi = self._stacked_chains(tuple(arms))
        ref = np.clip(np.stack([np.asarray(seeds[a], float).reshape(7) for a in arms]), lo, hi)
        T = np.stack([np.asarray(poses[a], float) for a in arms])
        q, done = _dls(O, base, tip, lo, hi, T, ref, 25, 25, 0.005, 1e-4, 1e-3, 0.8)
        return {a: (q[i] if done[i] and self._verify(a, q[i], T[i]) else None) for i, a in enumerate(arms)}

    def _stacked_chains(self, arms: tuple[str, ...]) -> tuple[np.ndarray, ...]:
        """The chains of ``arms`` stacked one per row: joint origins (A, 7, 4, 4), base and
        tip (A, 4, 4), joint limits (A, 7); built once."""
        cache = self.__dict__.setdefault("_stacked", {})
        if arms not in cache:
            chains = [self._chains[a] for a in arms]
            cache[arms] = (np.stack([c.O for c in chains]), np.stack([c.base for c in chains]),
                           np.stack([c.tip for c in chains]),
                           np.stack([self._lower[self.arm_slice(a)] for a in arms]),
                           np.stack([self._upper[self.arm_slice(a)] for a in arms]))
        return cache[arms]

    def _verify(self, arm: str, q7: np.ndarray, T_tip: np.ndarray) -> bool:
        """Whether ``q7``, a row the :class:`ArmChain` reported converged, puts the tip at
        ``T_tip`` within 2 mm / 2 deg by the simulator's FK. When the chain agrees with the
        simulator (:meth:`_chain_agrees`), convergence (0.1 mm, 0.06 deg by the chain's FK)
        already implies it, so nothing is recomputed."""
        if self._chain_agrees(arm):
            return True
        cm, deg = pose_error(self.fk(arm, q7), T_tip)
        return cm <= IK_TOL_M * 100 and deg <= IK_TOL_DEG

    def _chain_agrees(self, arm: str) -> bool:
        """Whether the arm's :class:`ArmChain` FK agrees with the simulator's (checked once
        per robot at random configurations, to 1 micrometre)."""
        agrees = self.__dict__.setdefault("_chain_agreement", {})
        if arm not in agrees:
            chain = self._chains[arm]
            Q = np.random.default_rng(5).uniform(chain.lower, chain.upper, (8, 7))
            T_chain = chain.fk(Q)[0]
            agrees[arm] = all(np.abs(self.fk(arm, q) - T).max() < 1e-6 for q, T in zip(Q, T_chain))
        return agrees[arm]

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

    @staticmethod
    def _check_arm(arm: str) -> None:
        if arm not in ARM_NAMES:
            raise ValueError(f"unknown arm {arm!r}; arms are 'left' and 'right'")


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

