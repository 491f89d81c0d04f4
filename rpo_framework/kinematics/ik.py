"""Global IK: distinct IK solutions of an arm at a pose, nearest to a seed first.

The robot's own IK is local (it follows the seed); :func:`ik_candidates` adds the answers
of a batched solve from the seed library of the arm's identified
:class:`~rpo_framework.kinematics.model.ArmModel`, polished and verified by the robot's IK.
"""

from __future__ import annotations

from typing import Callable, Iterator

import numpy as np

from ..interfaces import Robot
from .model import LIMIT_SAFETY, arm_model


def local_ik(robot: Robot, arm: str, T: np.ndarray, seed: np.ndarray) -> np.ndarray | None:
    """The robot's IK from ``seed`` only (:meth:`~rpo_framework.interfaces.Robot.ik_seeded`:
    no restarts from other seeds), as a float array."""
    q = robot.ik_seeded(arm, T, seed)
    return None if q is None else np.asarray(q, float)


#: Library seeds (nearest to the target pose) of the global IK in :func:`ik_candidates`.
N_LIBRARY_SEEDS = 40


def ik_candidates(robot: Robot, arm: str, T: np.ndarray, seed: np.ndarray,
                  max_candidates: int = 8) -> Iterator[np.ndarray]:
    """Distinct IK solutions of ``arm`` at ``T``, nearest to ``seed`` first, found globally.

    Yields the robot's own (local) IK answer from ``seed`` first; only when more are asked
    for, the robot's batched IK (``robot.ik_batch``; by default the identified
    :class:`~rpo_framework.kinematics.model.ArmModel`'s) runs from ``seed`` and the :class:`~rpo_framework.kinematics.model.ArmModel` library's seeds
    nearest to ``T``, and the robot's IK polishes and verifies each distinct answer unless
    ``robot.ik_batch_exact(arm)`` (so every yielded solution satisfies the robot's IK
    contract).
    """
    seed = np.asarray(seed, float)
    found: list[np.ndarray] = []

    def new(q: np.ndarray) -> bool:
        return all(np.max(np.abs(q - f)) > 0.05 for f in found)

    model = arm_model(robot, arm)
    local = local_ik(robot, arm, T, seed)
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
        def solver(T_: np.ndarray, Q_: np.ndarray, it: int, pat: int) -> np.ndarray:
            return robot.ik_batch(arm, T_, Q_, it, pat)

        # a robot whose batched solutions already satisfy its IK contract needs no polish
        exact = bool(robot.ik_batch_exact(arm))
        for guess in model.ik(T, np.vstack([seed, model.nearest_seeds(T, N_LIBRARY_SEEDS)]), solver=solver):
            if len(found) >= max_candidates:
                return
            if not new(guess):
                continue
            q = guess if exact else local_ik(robot, arm, T, guess)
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


__all__ = ["N_LIBRARY_SEEDS", "ik_candidates", "local_ik", "solve_ik"]
