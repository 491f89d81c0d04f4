"""FeasibleMotion: the generic two-stage feasibility check of a skill's motion.

A skill describes its motion in Cartesian space as a :class:`CartesianMotion`: a list of
:class:`MotionSegment` (approach, press, manipulate, release, ...), each a sparse sequence
of palm tip poses per active arm, the object's world pose along it (when it moves) and the
robot-object contacts it allows. :func:`check_motion` turns it into joint space and checks
it the way MoveIt's ``compute_cartesian_path`` does in the paper (appendix, "Feasibility
Checks"):

Stage 1 (cheap): inverse kinematics at the *start* configuration (palms at first contact)
and at the *final* configuration (palms at the end of the manipulation, object at its
subgoal), then robot collisions there: arms and palms against the surfaces, the robot
body, each other and the object, except the intended palm-object contacts. Failures are
:attr:`~rpo_framework.interfaces.FailureMode.COLLIDING_START` and
:attr:`~rpo_framework.interfaces.FailureMode.COLLIDING_GOAL`; a contact or final pose
without any IK solution is :attr:`~rpo_framework.interfaces.FailureMode.INFEASIBLE_PATH`
(at stage 1). The IK here is global and collision-aware: the robot's own (local) IK from
the home configuration first, then, when that fails or collides, distinct solutions of a
batched damped-least-squares IK on an :class:`ArmModel` identified from ``robot.fk``
(polished and verified by the robot's IK), preferring solutions away from joint limits;
for two arms, combinations in order of rank.

Stage 2 (only when stage 1 passes): IK along the whole Cartesian path, each waypoint seeded
from the previous one (the robot's local IK, like MoveIt's cartesian path), rejecting joint
jumps larger than ``max_joint_jump`` between consecutive waypoints (a branch switch),
joint limits, a minimum Yoshikawa manipulability ``sqrt(det(J J^T))`` against
singularities (the robot's ``jacobian(arm, q)`` when it offers one, else the identified
model's, else finite differences of FK), robot collisions along the path (with the object
moved along its path while it is carried) and, for segments that carry the object through
the air, the object's own clearance from the support surfaces. When tracking a segment
fails, it is retried with seeds interpolated towards IK solutions at the segment's far
end, and the whole path from the next start configuration (``start_attempts``). When the
path fails from all of them, the first ``layer_starts`` are tried again with a layered
search through each waypoint's IK solutions (:func:`_track_layers`): one start
configuration's tracked branch can run into a joint limit in the middle of a carry although
every waypoint is reachable (on the skills benchmark's stream this was most of the
grasp-reorient rejections). Any failure is
:attr:`~rpo_framework.interfaces.FailureMode.INFEASIBLE_PATH`; its reason is the first
tracking failure.

The check leaves the world exactly as it found it: collision queries see the object where
the motion puts it through the robot's ``object_at(T)`` override when it has one (the
pybullet backend answers queries in a separate kinematic world), otherwise the object is
teleported inside a ``snapshot()``/``restore()`` pair; the robot queries (``ik``, ``fk``,
``in_collision``) do not change the simulated state. The joint-space result is stored on
the segments (``segment.q``) and returned as ``Feasibility.motion`` so that execution
reuses it; waypoints are sparse (the skills use 2 cm / 10 degrees) and execution
densifies them.
"""

from __future__ import annotations

import inspect
import itertools
import weakref
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from .geometry import invert, slerp_rotations, transform_points
from .interfaces import Backend, FailureMode, Feasibility, Robot

Pair = tuple[str, str]

#: IK solutions with a joint closer than this (rad) to a limit are tried last: a path
#: starting there can hardly move.
LIMIT_SAFETY = 0.1


# --------------------------------------------------------------------------- motion model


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
        q: ``(W, 14)`` joint solution, filled by :func:`check_motion`.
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
                raise ValueError("the motion has not been solved (run check_motion first)")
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
            solutions (:func:`_track_layers`) keeping this many per waypoint (0: no search).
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


# ------------------------------------------------------------------------------- helpers


def _skew(w: np.ndarray) -> np.ndarray:
    W = np.zeros(w.shape[:-1] + (3, 3))
    W[..., 0, 1], W[..., 0, 2], W[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    W[..., 1, 0], W[..., 2, 0], W[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return W


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products over the last axis (``np.cross`` is slow for small batches)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _poe(S: np.ndarray, W: np.ndarray, WW: np.ndarray, M: np.ndarray,
         q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Product-of-exponentials FK and geometric Jacobians, one chain per row: screw axes
    ``S`` ``(B, n, 6)``, their skew matrices ``W`` and squares ``WW`` ``(B, n, 3, 3)``,
    home poses ``M`` ``(B, 4, 4)``, joints ``q`` ``(B, n)``."""
    B, n = q.shape
    s, c, t = np.sin(q)[..., None, None], np.cos(q)[..., None, None], q[..., None, None]
    E = np.zeros((B, n, 4, 4))
    E[..., :3, :3] = np.eye(3) + s * W + (1 - c) * WW
    G = t * np.eye(3) + (1 - c) * W + (t - s) * WW
    E[..., :3, 3] = np.einsum("bnij,bnj->bni", G, S[..., 3:])
    E[..., 3, 3] = 1.0
    T = np.repeat(np.eye(4)[None], B, axis=0)
    ws, vs = [], []
    for j in range(n):
        R, p = T[:, :3, :3], T[:, :3, 3]
        w = np.einsum("bij,bj->bi", R, S[:, j, :3])
        ws.append(w)
        vs.append(np.einsum("bij,bj->bi", R, S[:, j, 3:]) + _cross(p, w))
        T = T @ E[:, j]
    T = T @ M
    w, v = np.stack(ws, 1), np.stack(vs, 1)  # (B, n, 3)
    lin = v + _cross(w, np.broadcast_to(T[:, None, :3, 3], w.shape))
    return T, np.concatenate([np.swapaxes(lin, 1, 2), np.swapaxes(w, 1, 2)], axis=1)


def _rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """World-frame rotation vectors ``log(R_target R^T)`` for batches ``(..., 3, 3)``."""
    E = R_target @ np.swapaxes(R, -1, -2)
    v = 0.5 * np.stack([E[..., 2, 1] - E[..., 1, 2], E[..., 0, 2] - E[..., 2, 0], E[..., 1, 0] - E[..., 0, 1]], -1)
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    c = (np.trace(E, axis1=-2, axis2=-1)[..., None] - 1.0) / 2.0
    ang = np.arctan2(s, c)
    return np.where(s > 1e-12, v / np.maximum(s, 1e-12) * ang, v)


class ArmModel:
    """Product-of-exponentials kinematics of one arm, identified from ``robot.fk``.

    FK is ``exp([S_1] q_1) ... exp([S_7] q_7) M`` with ``M = fk(0)``; each screw axis
    ``S_j`` is recovered from the tip poses at ``q_j = ±0.5, ±1`` rad (rotation axis from
    the relative rotation, a point on the axis by least squares). Any serial arm of
    revolute joints is identified exactly; :meth:`identify` verifies the model against
    ``robot.fk`` at random configurations and returns ``None`` when it does not match.
    The model gives batched FK and geometric Jacobians (``(B, 6, 7)``, linear rows first)
    and a batched damped-least-squares IK used to find IK solutions far from any seed
    (the robot's own IK is local); its answers are always polished and verified by the
    robot's IK.
    """

    def __init__(self, S: np.ndarray, M: np.ndarray, lower: np.ndarray, upper: np.ndarray, n_seeds: int = 31,
                 library_size: int = 4096):
        self.S, self.M = np.asarray(S, float), np.asarray(M, float)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.n = len(self.S)
        self._W = _skew(self.S[:, :3])
        self._WW = self._W @ self._W
        rng = np.random.default_rng(7)  # fixed: IK answers are deterministic
        mid = (self.lower + self.upper) / 2
        span = (self.upper - self.lower) / 2
        self.spread_seeds = np.clip(mid + span * rng.uniform(-0.9, 0.9, (n_seeds, self.n)), self.lower, self.upper)
        # a library of configurations and their tip poses: seeds near a target pose converge
        # in a few iterations (random seeds rarely do)
        self.lib_q = np.clip(mid + span * rng.uniform(-0.95, 0.95, (library_size, self.n)), self.lower, self.upper)
        T_lib = np.concatenate([self.fk(self.lib_q[i:i + 512]) for i in range(0, library_size, 512)])
        self.lib_p, self.lib_R = T_lib[:, :3, 3], T_lib[:, :3, :3].reshape(-1, 9)

    def nearest_seeds(self, T: np.ndarray, k: int) -> np.ndarray:
        """The ``k`` library configurations whose tip poses are nearest to ``T`` (position
        in metres plus 0.1 times the Frobenius distance of the rotations)."""
        T = np.asarray(T, float)
        dp, dR = self.lib_p - T[:3, 3], self.lib_R - T[:3, :3].ravel()
        d = np.sqrt(np.einsum("ij,ij->i", dp, dp)) + 0.1 * np.sqrt(np.einsum("ij,ij->i", dR, dR))
        k = min(k, len(d))
        idx = np.argpartition(d, k - 1)[:k]
        return self.lib_q[idx[np.argsort(d[idx], kind="stable")]]

    @classmethod
    def identify(cls, robot: Robot, arm: str, tol: float = 1e-5) -> "ArmModel | None":
        from scipy.spatial.transform import Rotation

        lo, hi = robot.joint_limits()
        sl = robot.arm_slice(arm)
        lo, hi = np.asarray(lo, float)[sl], np.asarray(hi, float)[sl]
        n = len(lo)
        q0 = np.zeros(n)
        M = robot.fk(arm, q0)
        M_inv = invert(M)
        S = np.zeros((n, 6))
        for j in range(n):
            A, b, ws = [], [], []
            for th in (-1.0, -0.5, 0.5, 1.0):
                dq = q0.copy()
                dq[j] = th
                E = robot.fk(arm, dq) @ M_inv
                ws.append(Rotation.from_matrix(E[:3, :3]).as_rotvec() / th)
                A.append(np.eye(3) - E[:3, :3])
                b.append(E[:3, 3])
            w = np.mean(ws, axis=0)
            if np.linalg.norm(w) < 0.5:
                return None  # not a revolute joint
            w /= np.linalg.norm(w)
            p = np.linalg.lstsq(np.concatenate(A), np.concatenate(b), rcond=None)[0]
            S[j, :3], S[j, 3:] = w, -np.cross(w, p)
        model = cls(S, M, lo, hi)
        rng = np.random.default_rng(3)
        for _ in range(4):
            q = rng.uniform(lo, hi)
            if np.max(np.abs(model.fk(q)[0] - robot.fk(arm, q))) > tol:
                return None
        return model

    def fk_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip poses ``(B, 4, 4)`` and geometric Jacobians ``(B, 6, 7)`` for ``q`` ``(B, 7)``."""
        q = np.atleast_2d(np.asarray(q, float))
        B = len(q)
        return _poe(np.broadcast_to(self.S, (B,) + self.S.shape), np.broadcast_to(self._W, (B,) + self._W.shape),
                    np.broadcast_to(self._WW, (B,) + self._WW.shape), np.broadcast_to(self.M, (B, 4, 4)), q)

    def fk(self, q: np.ndarray) -> np.ndarray:
        return self.fk_jacobian(q)[0]

    def centered(self, q: np.ndarray) -> np.ndarray:
        """``q`` with every joint whose range spans more than a turn moved by whole turns
        to the value nearest the middle of its range (same tip pose, most room to turn)."""
        q = np.array(q, float)
        mid = (self.lower + self.upper) / 2
        wraps = (self.upper - self.lower) > 2 * np.pi
        if wraps.any():
            k = np.round((q[..., wraps] - mid[wraps]) / (2 * np.pi))
            shifted = q[..., wraps] - 2 * np.pi * k
            ok = (shifted >= self.lower[wraps]) & (shifted <= self.upper[wraps])
            q[..., wraps] = np.where(ok, shifted, q[..., wraps])
        return q

    def limit_margin(self, q: np.ndarray) -> np.ndarray:
        """Smallest distance (rad) of any joint to its limits, per row of ``q``."""
        q = np.atleast_2d(q)
        return np.min(np.minimum(q - self.lower, self.upper - q), axis=1)

    def manipulability(self, q: np.ndarray) -> np.ndarray:
        """Yoshikawa measure ``sqrt(det(J J^T))`` for each row of ``q`` ``(B, 7)``."""
        _, J = self.fk_jacobian(q)
        return np.sqrt(np.maximum(np.linalg.det(J @ np.swapaxes(J, 1, 2)), 0.0))

    def ik(self, T: np.ndarray, seeds: np.ndarray, iters: int = 40, extra_iters: int = 6, damping: float = 0.05,
           max_step: float = 0.3, tol_m: float = 1e-4, tol_rad: float = 1e-3,
           solver: Callable[..., np.ndarray] | None = None) -> np.ndarray:
        """Batched damped-least-squares IK from every row of ``seeds``, clamped to the
        limits. Once a seed converges the others get ``extra_iters`` more iterations.
        Returns the distinct converged solutions ``(K, 7)``, closest to ``seeds[0]``
        first (``K = 0`` when none converged). ``solver(T, seeds, iters, patience)``, a
        robot's own batched solver (``robot.ik_batch``), replaces the model's iterations."""
        seeds = np.clip(np.atleast_2d(np.asarray(seeds, float)), self.lower, self.upper)
        T = np.asarray(T, float)
        if solver is not None:
            return self.rank(solver(T, seeds, iters + extra_iters, extra_iters), seeds[0])
        q = seeds.copy()
        I6 = damping ** 2 * np.eye(6)
        stop_at = iters
        done = np.zeros(len(q), bool)
        for it in range(iters + extra_iters):
            Tq, J = self.fk_jacobian(q)
            e = np.concatenate([T[:3, 3] - Tq[:, :3, 3], _rotation_error(T[:3, :3], Tq[:, :3, :3])], axis=1)
            done = (np.linalg.norm(e[:, :3], axis=1) < tol_m) & (np.linalg.norm(e[:, 3:], axis=1) < tol_rad)
            if done.any() and stop_at == iters:
                stop_at = min(iters, it + extra_iters)
            if it >= stop_at or done.all():
                break
            A = J @ np.swapaxes(J, 1, 2) + I6
            dq = np.einsum("bji,bj->bi", J, np.linalg.solve(A, e[..., None])[..., 0])
            dq *= np.minimum(1.0, max_step / np.maximum(np.abs(dq).max(axis=1, keepdims=True), 1e-12))
            dq[done] = 0.0
            q = np.clip(q + dq, self.lower, self.upper)
        return self.rank(q[done], seeds[0])

    def rank(self, sols: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """Distinct IK solutions ``sols`` (K, 7), centred (:meth:`centered`), nearest to
        ``ref`` first and those on a joint limit last."""
        sols = self.centered(np.asarray(sols, float).reshape(-1, self.n))
        if len(sols) == 0:
            return sols
        # nearest to the first seed first, solutions on a joint limit last
        near_limit = self.limit_margin(sols) < LIMIT_SAFETY
        sols = sols[np.lexsort((np.max(np.abs(sols - ref), axis=1), near_limit))]
        # greedy: a solution is kept when it differs (> 0.05 rad in some joint) from every
        # kept one before it
        close = np.max(np.abs(sols[:, None] - sols[None]), axis=2) <= 0.05
        keep = np.zeros(len(sols), bool)
        for i in range(len(sols)):
            keep[i] = not np.any(close[i, :i] & keep[:i])
        return sols[keep]


_MODELS: "weakref.WeakKeyDictionary[Robot, dict[str, ArmModel | None]]" = weakref.WeakKeyDictionary()


_MODELS_BY_KEY: dict[Any, ArmModel | None] = {}


def arm_model(robot: Robot, arm: str) -> ArmModel | None:
    """The identified :class:`ArmModel` of ``robot``'s ``arm``, or ``None`` when the
    robot's FK is not that of a revolute serial arm.

    Cached per robot, and across robots by ``robot.kinematics_key`` when the robot has one
    (a hashable that is equal for robots with the same kinematics and joint limits: the
    shipped backends give one per robot description, so a new scene does not identify
    its arms again)."""
    key = getattr(robot, "kinematics_key", None)
    if key is not None:
        if (key, arm) not in _MODELS_BY_KEY:
            _MODELS_BY_KEY[(key, arm)] = ArmModel.identify(robot, arm)
        return _MODELS_BY_KEY[(key, arm)]
    try:
        models = _MODELS.setdefault(robot, {})
    except TypeError:  # robot objects that cannot be weakly referenced: no cache
        models = {}
    if arm not in models:
        models[arm] = ArmModel.identify(robot, arm)
    return models[arm]


#: Library seeds (nearest to the target pose) of the global IK in :func:`ik_candidates`.
N_LIBRARY_SEEDS = 40


def ik_candidates(robot: Robot, arm: str, T: np.ndarray, seed: np.ndarray,
                  max_candidates: int = 8) -> Iterator[np.ndarray]:
    """Distinct IK solutions of ``arm`` at ``T``, nearest to ``seed`` first, found globally.

    Yields the robot's own (local) IK answer from ``seed`` first; only when more are asked
    for, the identified :class:`ArmModel` runs a batched IK from ``seed`` and spread-out
    seeds, and the robot's IK polishes and verifies each distinct answer (so every yielded
    solution satisfies the robot's IK contract).
    """
    seed = np.asarray(seed, float)
    found: list[np.ndarray] = []

    def new(q: np.ndarray) -> bool:
        return all(np.max(np.abs(q - f)) > 0.05 for f in found)

    model = arm_model(robot, arm)
    local = _local_ik(robot, arm, T, seed)
    if local is not None and model is not None:
        local = model.centered(local)
    deferred = None
    if local is not None:
        if model is not None and model.limit_margin(local)[0] < LIMIT_SAFETY:
            deferred = local  # on a joint limit: offered after the solutions that are not
        else:
            found.append(local)
            yield local
    if model is not None:
        batch = getattr(robot, "ik_batch", None)
        solver = (lambda T_, Q_, it, pat: batch(arm, T_, Q_, it, pat)) if callable(batch) else None
        # a robot whose batched solutions already satisfy its IK contract needs no polish
        exact = solver is not None and bool(getattr(robot, "ik_batch_exact", lambda a: False)(arm))
        for guess in model.ik(T, np.vstack([seed, model.nearest_seeds(T, N_LIBRARY_SEEDS)]), solver=solver):
            if len(found) >= max_candidates:
                return
            if not new(guess):
                continue
            q = guess if exact else _local_ik(robot, arm, T, guess)
            if q is not None:
                q = model.centered(q)
            if q is not None and new(q):
                if deferred is not None and model.limit_margin(q)[0] < LIMIT_SAFETY and new(deferred):
                    found.append(deferred)
                    yield deferred
                    deferred = None
                found.append(q)
                yield q
    if deferred is not None and new(deferred) and len(found) < max_candidates:
        yield deferred


def solve_ik(robot: Robot, arm: str, T: np.ndarray, seed: np.ndarray,
             valid: Callable[[np.ndarray], bool] | None = None, max_candidates: int = 8) -> np.ndarray | None:
    """The first of :func:`ik_candidates` that is ``valid`` (e.g. collision-free); when
    solutions exist but none is valid, the nearest one; ``None`` when there is none."""
    first = None
    for q in ik_candidates(robot, arm, T, seed, max_candidates):
        if valid is None or valid(q):
            return q
        if first is None:
            first = q
    return first


class _FreeConfigurations:
    """Collision-free configurations of several arms at given tip poses, best first.

    Each arm's IK candidates (nearest to the seed first, computed only as far as needed)
    are screened alone (the other arms at ``base``); combinations are tried in order of
    rank sum and checked together. ``reason`` and ``out_of_reach`` tell why there is none:
    an arm without any IK solution, or collisions.
    """

    def __init__(self, robot: Robot, arms: Sequence[str], poses: dict[str, np.ndarray], seed: np.ndarray,
                 base: np.ndarray, allow: Sequence[Pair], max_candidates: int = 8, max_rank: int = 3):
        self.robot, self.arms, self.poses, self.allow = robot, list(arms), poses, allow
        self.seed, self.base = np.asarray(seed, float), np.asarray(base, float)
        self.max_rank = max_rank
        self.reason: str = ""
        self.out_of_reach = False
        self._gens = {a: ik_candidates(robot, a, poses[a], self.seed[robot.arm_slice(a)], max_candidates)
                      for a in self.arms}
        self._free: dict[str, list[np.ndarray]] = {a: [] for a in self.arms}
        self._done = {a: False for a in self.arms}
        self._seen_any = {a: False for a in self.arms}

    def _candidate(self, arm: str, i: int) -> np.ndarray | None:
        """The ``i``-th collision-free (alone) IK candidate of ``arm``, or ``None``."""
        free = self._free[arm]
        sl = self.robot.arm_slice(arm)
        while len(free) <= i and not self._done[arm]:
            cand = next(self._gens[arm], None)
            if cand is None:
                self._done[arm] = True
                if not self._seen_any[arm]:
                    self.out_of_reach = True
                    self.reason = f"{arm} pose is out of reach (no IK)"
                break
            self._seen_any[arm] = True
            q = self.base.copy()
            q[sl] = cand
            rep = self.robot.in_collision(q, allow=self.allow)
            if not rep:
                free.append(cand)
            elif not self.reason:
                self.reason = f"collides: {_pairs(rep)}"
        return free[i] if i < len(free) else None

    def __iter__(self) -> Iterator[np.ndarray]:
        n = len(self.arms)
        for total in range(n * self.max_rank):
            for ix in itertools.product(range(self.max_rank), repeat=n):
                if sum(ix) != total:
                    continue
                cands = [self._candidate(a, i) for a, i in zip(self.arms, ix)]
                if any(c is None for c in cands):
                    if any(self._free[a] == [] and self._done[a] for a in self.arms):
                        return  # an arm has no collision-free solution at all
                    continue
                q = self.base.copy()
                for a, c in zip(self.arms, cands):
                    q[self.robot.arm_slice(a)] = c
                if n > 1:
                    rep = self.robot.in_collision(q, allow=self.allow)
                    if rep:
                        self.reason = self.reason or f"collides: {_pairs(rep)}"
                        continue
                yield q


_LOCAL_IK_KW: dict[type, dict] = {}


def _local_ik(robot: Robot, arm: str, T: np.ndarray, seed: np.ndarray) -> np.ndarray | None:
    """The robot's IK from ``seed`` only (no restarts from other seeds where the robot's
    ``ik`` takes a ``restarts`` keyword, as the pybullet robot does)."""
    kw = _LOCAL_IK_KW.get(type(robot))
    if kw is None:
        try:
            params = inspect.signature(robot.ik).parameters
        except (TypeError, ValueError):
            params = {}
        kw = {"restarts": 0} if "restarts" in params else {}
        _LOCAL_IK_KW[type(robot)] = kw
    q = robot.ik(arm, T, seed, **kw)
    return None if q is None else np.asarray(q, float)


def manipulability(robot: Robot, arm: str, q_arm: np.ndarray, fd_step: float = 1e-4) -> float:
    """Yoshikawa manipulability ``sqrt(det(J J^T))`` of ``arm`` at ``q_arm`` (7,).

    Uses ``robot.jacobian(arm, q_arm)`` (6x7, linear rows first) when the robot provides
    it, the identified :class:`ArmModel` otherwise, or a forward-difference Jacobian of
    ``robot.fk`` when the arm cannot be identified.
    """
    jac = getattr(robot, "jacobian", None)
    if callable(jac):
        J = np.asarray(jac(arm, q_arm), float)
    else:
        model = arm_model(robot, arm)
        if model is not None:
            return float(model.manipulability(np.asarray(q_arm, float)[None])[0])
        J = numerical_jacobian(robot, arm, q_arm, fd_step)
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


def _manipulability_batch(robot: Robot, arm: str, Q: np.ndarray, fd_step: float) -> np.ndarray:
    """Manipulability of every row of ``Q``: in one batched call of the identified
    :class:`ArmModel` (exact for a revolute arm, verified against ``robot.fk``), else one
    Jacobian per row."""
    model = arm_model(robot, arm)
    if model is not None:
        return model.manipulability(Q)
    return np.array([manipulability(robot, arm, q, fd_step) for q in Q])


def numerical_jacobian(robot: Robot, arm: str, q_arm: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """6x7 geometric Jacobian of the tip (world frame, linear rows first) by central
    differences of ``robot.fk``."""
    q_arm = np.asarray(q_arm, float)
    J = np.empty((6, len(q_arm)))
    for j in range(len(q_arm)):
        dq = q_arm.copy()
        dq[j] += h
        Tp = robot.fk(arm, dq)
        dq[j] -= 2 * h
        Tm = robot.fk(arm, dq)
        J[:3, j] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        dR = Tp[:3, :3] @ Tm[:3, :3].T
        J[3:, j] = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (4.0 * h)
    return J


def _surface_boxes(backend: Backend) -> list[tuple[np.ndarray, np.ndarray]]:
    """(inverse top-frame pose, half extents incl. thickness below the top) per surface."""
    out = []
    try:
        surfaces = backend.surfaces()
    except Exception:  # a backend without surface descriptions: no clearance check
        return out
    for s in surfaces.values():
        top = getattr(s, "top_frame", None)
        size = getattr(s, "size", None)
        if top is None or size is None:
            continue
        out.append((invert(s.top_frame()), np.asarray(size, float)))
    return out


def object_clear_of_surfaces(points: np.ndarray, poses: np.ndarray, start_pose: np.ndarray,
                             boxes: Sequence[tuple[np.ndarray, np.ndarray]], clearance: float) -> int | None:
    """Index of the first object pose at which the object's ``points`` (taken at
    ``start_pose``) come within ``clearance`` of a surface box, or ``None``."""
    if not boxes or len(points) == 0:
        return None
    T_inv0 = invert(start_pose)
    local = transform_points(T_inv0, points)  # points in the object frame
    for k, P in enumerate(poses):
        world = transform_points(P, local)
        for T_inv, size in boxes:
            q = transform_points(T_inv, world)
            inside = ((np.abs(q[:, 0]) <= size[0] / 2 + clearance) & (np.abs(q[:, 1]) <= size[1] / 2 + clearance)
                      & (q[:, 2] <= clearance) & (q[:, 2] >= -size[2] - clearance))
            if inside.any():
                return k
    return None


class _World:
    """Places the object for collision queries and puts everything back on exit.

    A robot that offers ``object_at(T)`` (a context manager under which its collision
    queries see the object at ``T``, as the pybullet backend's query world does) is used
    as is: the simulated world is never touched. Otherwise the object is teleported with
    ``set_object_pose`` inside a ``snapshot()``/``restore()`` pair.
    """

    def __init__(self, backend: Backend, robot: Robot):
        self.backend = backend
        self.robot = robot
        self._override = getattr(robot, "object_at", None)
        self._ctx = None
        self._snapshot = None
        self._current = None

    def __enter__(self) -> "_World":
        return self

    def place(self, T: np.ndarray) -> None:
        """Let the following collision queries see the object at world pose ``T``."""
        T = np.asarray(T, float)
        if self._current is not None and np.array_equal(T, self._current):
            return
        self._current = T.copy()
        if callable(self._override):
            if self._ctx is not None:
                self._ctx.__exit__(None, None, None)
            self._ctx = self._override(T)
            self._ctx.__enter__()
            return
        if self._snapshot is None:
            self._snapshot = self.backend.snapshot()
        self.backend.set_object_pose(T)

    def __exit__(self, *exc) -> None:
        if self._ctx is not None:
            self._ctx.__exit__(None, None, None)
            self._ctx = None
        if self._snapshot is not None:
            self.backend.restore(self._snapshot)
            self._snapshot = None


def _jump(qa: np.ndarray, qb: np.ndarray) -> float:
    return float(np.max(np.abs(qb - qa)))


# ------------------------------------------------------------------------------- the check


def check_motion(motion: CartesianMotion, backend: Backend,
                 settings: FeasibilitySettings = FeasibilitySettings()) -> Feasibility:
    """Run the two-stage FeasibleMotion on ``motion``; on success every segment's ``q`` is
    filled and the result's ``motion`` is ``motion``. The world is left as found."""
    robot = backend.robot
    with _World(backend, robot) as world:
        return _check(motion, robot, world, backend, settings)


def _limits(robot: Robot, margin: float) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = robot.joint_limits()
    return np.asarray(lo, float) + margin, np.asarray(hi, float) - margin


def _check(motion: CartesianMotion, robot: Robot, world: _World, backend: Backend,
           st: FeasibilitySettings) -> Feasibility:
    arms = motion.arms
    segs = motion.segments
    q_rest = np.asarray(motion.q_rest, float)

    # ------------------------------------------------------------------ stage 1
    start_seg = segs[motion.start_segment]
    g_seg, g_idx = motion.goal_index
    goal_seg = segs[g_seg]
    world.place(motion.object_pose)
    starts = _FreeConfigurations(robot, arms, {a: start_seg.palm[a][0] for a in arms}, q_rest, q_rest,
                                 start_seg.allow)
    start_iter = iter(starts)
    q_start = next(start_iter, None)
    if q_start is None:
        mode = FailureMode.INFEASIBLE_PATH if starts.out_of_reach else FailureMode.COLLIDING_START
        return Feasibility.failure(mode, f"start configuration: {starts.reason}", 1)

    goal_obj = goal_seg.object_poses[g_idx] if goal_seg.object_poses is not None else _object_pose_before(motion, g_seg)
    world.place(goal_obj)
    goals = _FreeConfigurations(robot, arms, {a: goal_seg.palm[a][g_idx] for a in arms}, q_start, q_rest,
                                goal_seg.allow)
    if next(iter(goals), None) is None:
        mode = FailureMode.INFEASIBLE_PATH if goals.out_of_reach else FailureMode.COLLIDING_GOAL
        return Feasibility.failure(mode, f"final configuration: {goals.reason}", 1)

    # ------------------------------------------------------------------ stage 2
    # The whole path from the best start configuration; when it fails, from the next ones.
    # Tracking first; then, from the first ``layer_starts`` of them, the layered search.
    failure = None
    tried = []
    for attempt in range(max(1, st.start_attempts)):
        if attempt > 0:
            q_start = next(start_iter, None)
            if q_start is None:
                break
        tried.append(q_start)
        result = _path(motion, robot, world, backend, st, q_start, layers=False)
        if result is None:
            return Feasibility.success(motion)
        failure = failure or result
    if st.layer_width > 0:
        for q_start in tried[: st.layer_starts]:
            if _path(motion, robot, world, backend, st, q_start, layers=True) is None:
                return Feasibility.success(motion)
    return failure


def _path(motion: CartesianMotion, robot: Robot, world: _World, backend: Backend, st: FeasibilitySettings,
          q_start: np.ndarray, layers: bool = False) -> Feasibility | None:
    """Stage 2 from ``q_start``; ``None`` when the path is feasible (``seg.q`` filled)."""
    arms = motion.arms
    segs = motion.segments
    q_rest = np.asarray(motion.q_rest, float)
    lo, hi = _limits(robot, st.joint_limit_margin)
    solved: list[np.ndarray | None] = [None] * len(segs)
    order = [(i, +1) for i in range(motion.start_segment, len(segs))] + \
            [(i, -1) for i in range(motion.start_segment - 1, -1, -1)]
    for i, direction in order:
        seg = segs[i]
        prev = (q_start if i == motion.start_segment else solved[i - 1][-1]) if direction > 0 else solved[i + 1][0]
        Q = _track(robot, arms, seg, prev, direction, st, lo, hi)
        if isinstance(Q, str):
            # Tracking from the previous waypoint drifted into a limit or switched branch:
            # retry with seeds interpolated towards IK solutions at the segment's far end.
            far = seg.n_waypoints - 1 if direction > 0 else 0
            ends = _FreeConfigurations(robot, arms, {a: seg.palm[a][far] for a in arms}, prev, prev, seg.allow)
            for q_end in itertools.islice(iter(ends), st.segment_retries):
                Q2 = _track(robot, arms, seg, prev, direction, st, lo, hi, toward=q_end)
                if not isinstance(Q2, str):
                    Q = Q2
                    break
        if isinstance(Q, str) and layers:
            # Still none: search the IK solutions of every waypoint, layer by layer.
            Q2 = _track_layers(robot, arms, seg, prev, direction, st, lo, hi)
            if not isinstance(Q2, str):
                Q = Q2
        if isinstance(Q, str):
            return Feasibility.failure(FailureMode.INFEASIBLE_PATH, Q, 2)
        solved[i] = Q

    # manipulability against singularities
    for i, seg in enumerate(segs):
        Q = solved[i]
        W = len(Q)
        ks = np.array(sorted(set(range(0, W, max(1, st.manipulability_stride))) | {W - 1}))
        for arm in arms:
            m = _manipulability_batch(robot, arm, Q[ks][:, robot.arm_slice(arm)], st.fd_step)
            if np.min(m) < st.min_manipulability:
                k = int(ks[int(np.argmin(m))])
                return Feasibility.failure(FailureMode.INFEASIBLE_PATH,
                                           f"{seg.label}: {arm} arm near a singularity at waypoint {k} "
                                           f"(manipulability {np.min(m):.2e})", 2)

    # collisions along the path
    boxes = None
    for i, seg in enumerate(segs):
        Q = solved[i]
        if seg.object_poses is None:
            world.place(_object_pose_before(motion, i))
            rep = robot.path_in_collision(Q, allow=seg.allow, max_step=st.collision_step)
            if rep:
                return Feasibility.failure(FailureMode.INFEASIBLE_PATH, f"{seg.label}: path collides: {_pairs(rep)}", 2)
        else:
            for k in range(len(Q)):
                world.place(seg.object_poses[k])
                rep = robot.in_collision(Q[k], allow=seg.allow)
                if rep:
                    return Feasibility.failure(FailureMode.INFEASIBLE_PATH,
                                               f"{seg.label}: collides at waypoint {k}: {_pairs(rep)}", 2)
        for k in seg.free_ends:
            world.place(seg.object_poses[k] if seg.object_poses is not None else _object_pose_before(motion, i))
            rep = robot.in_collision(Q[k], allow=())
            if rep:
                return Feasibility.failure(FailureMode.INFEASIBLE_PATH,
                                           f"{seg.label}: waypoint {k} must be free of contact: {_pairs(rep)}", 2)
        if seg.check_object_clearance and seg.object_poses is not None:
            if boxes is None:
                boxes = _surface_boxes(backend)
            k = object_clear_of_surfaces(motion.cloud_points, seg.object_poses, motion.object_pose, boxes,
                                         st.surface_clearance)
            if k is not None:
                return Feasibility.failure(FailureMode.INFEASIBLE_PATH,
                                           f"{seg.label}: the carried object hits a surface at waypoint {k}", 2)

    for seg, Q in zip(segs, solved):
        seg.q = Q
    return None


def _track(robot: Robot, arms: Sequence[str], seg: MotionSegment, prev: np.ndarray, direction: int,
           st: FeasibilitySettings, lo: np.ndarray, hi: np.ndarray,
           toward: np.ndarray | None = None) -> np.ndarray | str:
    """IK along one segment from the configuration ``prev`` at its near end (its first
    waypoint for ``direction > 0``, its last otherwise), each waypoint seeded from the one
    before, or, given ``toward`` (a configuration at the far end), from the joint-space
    interpolation between ``prev`` and ``toward``. Returns ``(W, 14)`` or a reason."""
    W = seg.n_waypoints
    # a robot's ``ik_local(poses, seeds)``: the local IK of several arms at once
    many = getattr(robot, "ik_local", None) if len(arms) > 1 else None
    Q = np.repeat(np.asarray(prev, float)[None], W, axis=0)
    idxs = list(range(1, W)) if direction > 0 else list(range(W - 2, -1, -1))
    q_prev = np.asarray(prev, float)
    for n, k in enumerate(idxs, start=1):
        if toward is not None:
            f = n / len(idxs)
            seed = (1 - f) * np.asarray(prev, float) + f * toward
        else:
            seed = q_prev
        q_k = q_prev.copy()
        if many is not None:  # all arms in one batched solve
            sols = many({a: seg.palm[a][k] for a in arms}, {a: seed[robot.arm_slice(a)] for a in arms})
        for arm in arms:
            sl = robot.arm_slice(arm)
            q = sols[arm] if many is not None else _local_ik(robot, arm, seg.palm[arm][k], seed[sl])
            if q is None:
                return f"{seg.label}: {arm} waypoint {k}/{W - 1} has no IK solution"
            q_k[sl] = q
        if _jump(q_prev, q_k) > st.max_joint_jump:
            return f"{seg.label}: joint jump of {_jump(q_prev, q_k):.2f} rad at waypoint {k}"
        if np.any(q_k < lo) or np.any(q_k > hi):
            return f"{seg.label}: joint limit at waypoint {k}"
        Q[k] = q_k
        q_prev = q_k
    return Q


def _densifies(robot: Robot, arm: str, A: np.ndarray, B: np.ndarray, qa: np.ndarray, qb: np.ndarray,
               pieces: int = 4) -> bool:
    """Whether the step from ``qa`` (palm at ``A``) to ``qb`` (at ``B``) survives execution's
    densification: at ``pieces - 1`` poses between ``A`` and ``B`` (linear translation,
    slerp) the local IK, seeded from the previous one, lands within ``EXEC_JUMP`` of the
    joint-space interpolation (execution falls back to that interpolation, off the
    Cartesian path, where it does not)."""
    f = np.arange(1, pieces) / pieces
    rots = slerp_rotations(A[:3, :3], B[:3, :3], f)
    q_prev = qa
    for n, fn in enumerate(f):
        T = np.eye(4)
        T[:3, :3] = rots[n]
        T[:3, 3] = (1 - fn) * A[:3, 3] + fn * B[:3, 3]
        q_lin = (1 - fn) * qa + fn * qb
        sol = _local_ik(robot, arm, T, q_prev)
        if sol is None or np.max(np.abs(sol - q_lin)) >= EXEC_JUMP:
            return False
        q_prev = sol
    return True


def _track_layers(robot: Robot, arms: Sequence[str], seg: MotionSegment, prev: np.ndarray, direction: int,
                  st: FeasibilitySettings, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | str:
    """One segment as a search through layers of IK solutions, one layer per waypoint.

    Tracking from one configuration follows one branch of the arm's self-motion, and a
    turn of the wrist can drive that branch into a joint limit although every waypoint is
    reachable. Here each arm's layer ``k`` holds the local IK answers seeded from the
    nodes of layer ``k - 1`` and a few global solutions (:func:`ik_candidates`), within the
    joint limits; a node joins when some node before it is within ``max_joint_jump`` and,
    for a jump over ``EXEC_JUMP / 2``, the step survives execution's densification
    (:func:`_densifies`).
    Each layer keeps the ``layer_width`` nodes whose largest jump so far is smallest; the
    path ends at the best node of the last layer. The arms are searched independently
    (collisions are checked on the result, as for :func:`_track`)."""
    W = seg.n_waypoints
    idxs = list(range(1, W)) if direction > 0 else list(range(W - 2, -1, -1))
    near = 0 if direction > 0 else W - 1
    Q = np.repeat(np.asarray(prev, float)[None], W, axis=0)
    for arm in arms:
        sl = robot.arm_slice(arm)
        lo_a, hi_a = lo[sl], hi[sl]
        nodes, cost = [np.asarray(prev, float)[sl]], [0.0]
        history: list[tuple[list[np.ndarray], list[int]]] = []
        k_prev = near
        for k in idxs:
            T = seg.palm[arm][k]
            cands = [_local_ik(robot, arm, T, q) for q in nodes]
            cands += list(itertools.islice(ik_candidates(robot, arm, T, nodes[0], st.layer_global + 1),
                                           st.layer_global + 1))
            found: list[tuple[float, np.ndarray, int]] = []
            for c in cands:
                if c is None or np.any(c < lo_a) or np.any(c > hi_a):
                    continue
                if any(np.max(np.abs(c - f)) < 0.02 for _, f, _ in found):
                    continue
                for pi in np.argsort([_jump(q, c) for q in nodes], kind="stable"):
                    q = nodes[pi]
                    j = _jump(q, c)
                    if j > st.max_joint_jump:
                        break
                    if j > EXEC_JUMP / 2 and not _densifies(robot, arm, seg.palm[arm][k_prev], T, q, c):
                        continue
                    found.append((max(cost[pi], j), c, int(pi)))
                    break
            if not found:
                return f"{seg.label}: {arm} waypoint {k}/{W - 1}: no IK solution continues the path"
            found.sort(key=lambda t: t[0])
            found = found[: st.layer_width]
            history.append((nodes, [f[2] for f in found]))
            nodes, cost = [f[1] for f in found], [f[0] for f in found]
            k_prev = k
        # back from the best node of the last layer
        pick = 0
        path = [nodes[pick]]
        for layer_nodes, parents in reversed(history):
            pick = parents[pick]
            path.append(layer_nodes[pick])
        path = path[::-1]  # path[n] belongs to waypoint near, then idxs[n - 1]
        for n, k in enumerate([near] + idxs):
            Q[k, sl] = path[n]
    return Q


#: rad: how far from the joint interpolation execution's IK may land between checked
#: waypoints before it falls back to the interpolation (see ``skills_base._densify``);
#: :func:`_track_layers` checks the steps it takes against it.
EXEC_JUMP = 0.2


def _object_pose_before(motion: CartesianMotion, seg_index: int) -> np.ndarray:
    """World pose of the object during segment ``seg_index`` when that segment does not
    move it: where the last moving segment before it left it, else the start pose."""
    for j in range(seg_index - 1, -1, -1):
        if motion.segments[j].object_poses is not None:
            return motion.segments[j].object_poses[-1]
    return motion.object_pose


def _pairs(rep: Any) -> str:
    pairs = getattr(rep, "pairs", None) or []
    return ", ".join(f"{a}-{b}" for a, b in pairs[:4]) or "collision"


__all__ = [
    "ArmModel",
    "CartesianMotion",
    "FeasibilitySettings",
    "LIMIT_SAFETY",
    "MotionSegment",
    "arm_model",
    "check_motion",
    "ik_candidates",
    "manipulability",
    "numerical_jacobian",
    "object_clear_of_surfaces",
    "solve_ik",
]
