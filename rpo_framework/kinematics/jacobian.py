"""Jacobians and the Yoshikawa manipulability ``sqrt(det(J J^T))`` of an arm."""

from __future__ import annotations

import numpy as np

from ..interfaces import Robot
from .model import arm_model


def manipulability(robot: Robot, arm: str, q_arm: np.ndarray, fd_step: float = 1e-4) -> float:
    """Yoshikawa manipulability ``sqrt(det(J J^T))`` of ``arm`` at ``q_arm`` (7,).

    Uses ``robot.jacobian(arm, q_arm)`` (6x7, linear rows first) when the robot provides
    it (is not ``None``), the identified :class:`~rpo_framework.kinematics.model.ArmModel` otherwise, or a central-difference
    Jacobian of ``robot.fk`` when the arm cannot be identified.
    """
    J = robot.jacobian(arm, q_arm)
    if J is not None:
        J = np.asarray(J, float)
    else:
        model = arm_model(robot, arm)
        if model is not None:
            return float(model.manipulability(np.asarray(q_arm, float)[None])[0])
        J = numerical_jacobian(robot, arm, q_arm, fd_step)
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


def manipulability_batch(robot: Robot, arm: str, Q: np.ndarray, fd_step: float) -> np.ndarray:
    """Manipulability of every row of ``Q``: in one batched call of the identified
    :class:`~rpo_framework.kinematics.model.ArmModel` (exact for a revolute arm, verified against ``robot.fk``), else one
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


__all__ = ["manipulability", "manipulability_batch", "numerical_jacobian"]
