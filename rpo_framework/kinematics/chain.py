"""The arms as the robot description's kinematic chains, and their numerical IK.

:class:`ArmChain` reads one arm's joint origins from the URDF text (:func:`arm_chain`:
the project's description, :mod:`rpo_framework.robot`) and gives batched forward
kinematics, geometric Jacobians and a batched damped-least-squares IK whose loop is
compiled (:mod:`~rpo_framework.kinematics.kernel`), with its own library of restart seeds
(6,000 uniform draws over the joint ranges, kept where the tip is over the table). It is
the IK of the shipped backends' robots (:class:`~rpo_framework.kinematics.chain_kinematics.ChainKinematics`).
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from typing import Sequence

import numpy as np

from ..geometry import make_transform, rpy_to_matrix
from ..robot import robot_config, urdf_text


class ArmChain:
    """Numerical IK of one 7-DOF arm from the robot description's joint origins (FK,
    Jacobians and the solver's loop compiled: :mod:`~rpo_framework.kinematics.kernel`).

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
        from .kernel import fk

        return fk(self.O, self.base, self.tip, np.ascontiguousarray(np.atleast_2d(q), dtype=float))

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip poses (B, 4, 4) and geometric Jacobians (B, 6, 7), world frame, linear rows
        first, for ``q`` (B, 7)."""
        from .kernel import jacobian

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
        q, done = batched_dls(self.O, self.base, self.tip, self.lower, self.upper, np.asarray(T, float), seeds, iters,
                       patience, lam, tol_p, tol_r, max_step)
        return q[done]


#: A row of :func:`batched_dls` whose error (m + 0.1 m/rad) has not fallen below this fraction of
#: its best for ``STALL_ITERS`` iterations has stalled (on a joint limit, at a
#: singularity, out of reach) and stops: most failed IK solves used to run all their
#: iterations, nearly half of a grasp-reorient feasibility check.
STALL_RATIO, STALL_ITERS = 0.9, 4


def batched_dls(O: np.ndarray, base: np.ndarray, tip: np.ndarray, lower: np.ndarray, upper: np.ndarray, T: np.ndarray,
         seeds: np.ndarray, iters: int, patience: int, lam: float, tol_p: float, tol_r: float,
         max_step: float) -> tuple[np.ndarray, np.ndarray]:
    """Batched damped least squares (see :meth:`ArmChain.solve`) of one chain (``O``
    (7, 4, 4), ``base``/``tip`` (4, 4), limits (7,)) towards one target ``T`` (4, 4), or
    of one chain and target per row (the same with a leading axis of ``len(seeds)``).
    Returns ``q`` (B, 7) after the iterations and the mask of the rows that converged.
    Rows that stall (:data:`STALL_RATIO`) stop early. The loop is compiled
    (:mod:`~rpo_framework.kinematics.kernel`)."""
    from .kernel import dls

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


__all__ = ["ArmChain", "STALL_ITERS", "STALL_RATIO", "arm_chain", "batched_dls"]
