"""An arm's kinematics identified from any robot's forward kinematics.

:class:`ArmModel` recovers the product-of-exponentials model of a revolute serial arm from
``robot.fk`` alone (so FeasibleMotion works with any :class:`~rpo_framework.interfaces.Robot`),
with batched FK, geometric Jacobians, manipulability, a numpy damped-least-squares IK, the
ranking of IK solutions (centred on wrapping joints, away from joint limits) and the seed
library of the global IK (:func:`rpo_framework.kinematics.ik_candidates`).
:func:`arm_model` caches one per robot (or per ``robot.kinematics_key``) and arm.
"""

from __future__ import annotations

import weakref
from typing import Any, Callable

import numpy as np

from ..geometry import invert
from ..interfaces import Robot

#: IK solutions with a joint closer than this (rad) to a limit are tried last: a path
#: starting there can hardly move.
LIMIT_SAFETY = 0.1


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

    It has its own seed library (4,096 uniform draws within 95 % of the joint ranges,
    generator seed 7, nearest by position plus 0.1 times the rotations' Frobenius
    distance), distinct from :class:`~rpo_framework.kinematics.chain.ArmChain`'s: the two
    libraries seed different searches (FeasibleMotion's global IK here, a robot's IK
    restarts there) and exchanging them changes which IK branches are found.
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

    def solve(self, T: np.ndarray, seeds: np.ndarray, iters: int = 40, extra_iters: int = 6,
              damping: float = 0.05, max_step: float = 0.3, tol_m: float = 1e-4, tol_rad: float = 1e-3) -> np.ndarray:
        """Batched damped-least-squares IK (numpy) from every row of ``seeds``, clamped to
        the limits. Once a seed converges the others get ``extra_iters`` more iterations.
        Returns the converged configurations ``(K, 7)`` in seed order, ``K >= 0`` (the
        default of :meth:`rpo_framework.interfaces.Robot.ik_batch`)."""
        seeds = np.clip(np.atleast_2d(np.asarray(seeds, float)), self.lower, self.upper)
        T = np.asarray(T, float)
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
        return q[done]

    def ik(self, T: np.ndarray, seeds: np.ndarray, iters: int = 40, extra_iters: int = 6, damping: float = 0.05,
           max_step: float = 0.3, tol_m: float = 1e-4, tol_rad: float = 1e-3,
           solver: Callable[..., np.ndarray] | None = None) -> np.ndarray:
        """Distinct IK solutions ``(K, 7)`` from every row of ``seeds`` (clamped to the
        limits), closest to ``seeds[0]`` first (:meth:`rank`; ``K = 0`` when none
        converged): :meth:`solve`, or ``solver(T, seeds, iters + extra_iters,
        extra_iters)``, a robot's own batched solver (``robot.ik_batch``), in its place."""
        seeds = np.clip(np.atleast_2d(np.asarray(seeds, float)), self.lower, self.upper)
        T = np.asarray(T, float)
        if solver is not None:
            return self.rank(solver(T, seeds, iters + extra_iters, extra_iters), seeds[0])
        return self.rank(self.solve(T, seeds, iters, extra_iters, damping, max_step, tol_m, tol_rad), seeds[0])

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
    key = robot.kinematics_key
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


__all__ = ["ArmModel", "LIMIT_SAFETY", "arm_model"]
