"""The kinematics half of a robot whose arms are the robot description's chains.

:class:`ChainKinematics` is a :class:`~rpo_framework.interfaces.Robot` that answers IK,
Jacobians and the optional kinematic capabilities (``ik_seeded``, ``ik_local``,
``ik_batch``, ``ik_batch_exact``, ``kinematics_key``) with one :class:`ArmChain` per arm
(shared by every robot in the process), verified by the subclass's own :meth:`fk`. A
simulator backend's robot adds FK and the collision queries
(``rpo_plugins.backends._common.ChainRobot`` and the pybullet and SAPIEN robots).
"""

from __future__ import annotations

import functools
import hashlib
from typing import Sequence

import numpy as np

from ..geometry import pose_error
from ..interfaces import ARMS, Robot
from ..robot import robot_config, urdf_text
from .chain import ArmChain, arm_chain, batched_dls

#: IK acceptance: FK of the solution within this distance (m) and angle (deg) of the target.
IK_TOL_M = 0.002
IK_TOL_DEG = 2.0


class ChainKinematics(Robot):
    """IK and Jacobians of both arms from their :class:`ArmChain` (see the module notes).

    Configurations are ``(14,)``: left arm then right arm, each in ``arm_joint_order``;
    ``lower`` and ``upper`` are the joint limits in that order, the home configuration is
    the robot facts'. A subclass implements :meth:`fk` (its simulator's), the collision
    queries and transit planning.
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray):
        self._lower = np.asarray(lower, float)
        self._upper = np.asarray(upper, float)
        home = robot_config()["home_configuration"]
        self._home = np.array([*home["left"], *home["right"]], float)
        self._chains: dict[str, ArmChain] = {arm: arm_chain(arm) for arm in ARMS}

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

    def ik_seeded(self, arm: str, T_tip: np.ndarray, seed: np.ndarray) -> np.ndarray | None:
        """:meth:`ik` from ``seed`` alone (``restarts=0``)."""
        return self.ik(arm, T_tip, seed, restarts=0)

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
        q, done = batched_dls(O, base, tip, lo, hi, T, ref, 25, 25, 0.005, 1e-4, 1e-3, 0.8)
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

    @staticmethod
    def _check_arm(arm: str) -> None:
        if arm not in ARMS:
            raise ValueError(f"unknown arm {arm!r}; arms are 'left' and 'right'")


__all__ = ["ChainKinematics", "IK_TOL_DEG", "IK_TOL_M"]
