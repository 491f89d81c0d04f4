"""Object keyframe paths: the SE(3) interpolation the palm skills build their motions from.

A skill's manipulation is a list of keyframes ``(label, K_from, K_to, carried)``, world
transforms of the object from its start pose (``PalmSkill.object_keyframes``); these
helpers interpolate between them (:func:`object_frame_path`, :func:`interpolate_poses`),
count the pieces a step bound needs (:func:`steps_between`), project a subgoal onto the
plane (:func:`planar_about`) and move the carried phases (:func:`shift_carried`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..geometry import geodesic_angle, make_transform, rotation_about, slerp_rotations


def interpolate_poses(A: np.ndarray, B: np.ndarray, n: int) -> np.ndarray:
    """``n + 1`` poses from ``A`` to ``B`` (both included): linear translation, slerp."""
    n = max(1, int(n))
    s = np.linspace(0.0, 1.0, n + 1)
    rots = slerp_rotations(A[:3, :3], B[:3, :3], s)
    out = np.repeat(np.eye(4)[None], n + 1, axis=0)
    out[:, :3, :3] = rots
    out[:, :3, 3] = (1 - s)[:, None] * A[:3, 3] + s[:, None] * B[:3, 3]
    return out


def steps_between(A: np.ndarray, B: np.ndarray, step: float, angle: float) -> int:
    """Number of pieces that keep consecutive poses within ``step`` metres / ``angle`` rad."""
    d = float(np.linalg.norm(B[:3, 3] - A[:3, 3]))
    a = geodesic_angle(A[:3, :3], B[:3, :3])
    return max(1, int(np.ceil(max(d / step, a / angle) - 1e-9)))


def object_frame_path(K_a: np.ndarray, K_b: np.ndarray, center: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Object transforms between keyframes ``K_a`` and ``K_b`` (world-frame transforms of the
    object from its start pose) interpolated about the moving ``center`` (the centroid at
    the start): the centroid travels on a straight line and the rotation is slerped.
    Returns ``(len(s), 4, 4)``."""
    c = np.asarray(center, float)
    ca, cb = K_a[:3, :3] @ c + K_a[:3, 3], K_b[:3, :3] @ c + K_b[:3, 3]
    rots = slerp_rotations(K_a[:3, :3], K_b[:3, :3], s)
    out = np.repeat(np.eye(4)[None], len(s), axis=0)
    out[:, :3, :3] = rots
    cs = (1 - s)[:, None] * ca + s[:, None] * cb
    out[:, :3, 3] = cs - np.einsum("nij,j->ni", rots, c)
    return out


def planar_about(T_o: np.ndarray, center: np.ndarray) -> np.ndarray:
    """The planar transform closest to ``T_o`` as seen from ``center``: the centroid goes
    where ``T_o`` sends it in x and y, keeps its height, and the rotation is the yaw."""
    T_o = np.asarray(T_o, float)
    c = np.asarray(center, float)
    R = T_o[:3, :3]
    yaw = np.arctan2(R[1, 0], R[0, 0]) if np.hypot(R[0, 0], R[1, 0]) > 1e-6 else np.arctan2(-R[0, 1], R[1, 1])
    Rz = rotation_about([0, 0, 1], yaw)
    c_new = R @ c + T_o[:3, 3]
    c_new[2] = c[2]
    return make_transform(Rz, c_new - Rz @ c)


def shift_carried(keyframes: list[tuple[str, np.ndarray, np.ndarray, bool]],
                  shift: Any) -> list[tuple[str, np.ndarray, np.ndarray, bool]]:
    """The keyframes with each carried phase ``K_a -> K_b`` moved by the world translation
    ``shift`` (m) as a detour: ``K_a`` to ``D K_a`` (``"<label>_out"``), the phase itself
    from ``D K_a`` to ``D K_b``, and back to ``K_b`` (``"<label>_back"``), all carried. The
    other phases stay as they are, so a lift and a place stay vertical: the object leaves
    and meets its support as without the shift."""
    D = make_transform(p=[float(v) for v in shift])
    out: list[tuple[str, np.ndarray, np.ndarray, bool]] = []
    for label, K_a, K_b, carried in keyframes:
        if carried:
            out += [(f"{label}_out", K_a, D @ K_a, True), (label, D @ K_a, D @ K_b, True),
                    (f"{label}_back", D @ K_b, K_b, True)]
        else:
            out.append((label, K_a, K_b, carried))
    return out
