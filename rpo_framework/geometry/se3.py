"""SE(3) helpers on 4x4 float64 homogeneous transforms.

This module is the one place in the project that converts between matrices and
7-vectors ``(x, y, z, qx, qy, qz, qw)`` (quaternions are scalar-last, xyzw).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.spatial.transform import Rotation


def make_transform(R=None, p=None) -> np.ndarray:
    """(3,3) rotation ``R`` (default I) and (3,) translation ``p`` (default 0) -> (4,4)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def invert(T) -> np.ndarray:
    """Inverse of a rigid (4,4) transform, using R^T rather than a general inverse."""
    T = np.asarray(T, float)
    R_t = T[:3, :3].T
    return make_transform(R_t, -R_t @ T[:3, 3])


def compose(*Ts) -> np.ndarray:
    """Left-to-right product of (4,4) transforms: ``compose(A, B) == A @ B``; () -> I."""
    return functools.reduce(np.matmul, (np.asarray(T, float) for T in Ts), np.eye(4))


def transform_points(T, P) -> np.ndarray:
    """Apply (4,4) ``T`` to points ``P`` (..., 3) -> (..., 3)."""
    T = np.asarray(T, float)
    return np.asarray(P, float) @ T[:3, :3].T + T[:3, 3]


def transform_vectors(T, V) -> np.ndarray:
    """Rotate direction vectors ``V`` (..., 3) by the rotation part of (4,4) ``T``."""
    return np.asarray(V, float) @ np.asarray(T, float)[:3, :3].T


def quat_to_matrix(q_xyzw) -> np.ndarray:
    """Quaternion (4,) xyzw -> (3,3) rotation (normalised; ValueError if zero)."""
    q = np.asarray(q_xyzw, float)
    if not np.linalg.norm(q) > 1e-12:
        raise ValueError(f"zero (or non-finite) quaternion: {q}")
    return Rotation.from_quat(q).as_matrix()


def matrix_to_quat(R) -> np.ndarray:
    """(3,3) rotation -> unit quaternion (4,) xyzw with canonical sign w >= 0."""
    q = Rotation.from_matrix(np.asarray(R, float)).as_quat()
    return -q if q[3] < 0 else q


def to_pose7(T) -> np.ndarray:
    """(4,4) transform -> (7,) ``(x, y, z, qx, qy, qz, qw)``."""
    T = np.asarray(T, float)
    return np.concatenate([T[:3, 3], matrix_to_quat(T[:3, :3])])


def from_pose7(v) -> np.ndarray:
    """(7,) ``(x, y, z, qx, qy, qz, qw)`` -> (4,4); the quaternion is normalised."""
    v = np.asarray(v, float)
    if v.shape != (7,):
        raise ValueError(f"pose7 must have shape (7,), got {v.shape}")
    return make_transform(quat_to_matrix(v[3:]), v[:3])


def rotation_about(axis, angle: float) -> np.ndarray:
    """(3,3) rotation by ``angle`` radians about ``axis`` (3,) (need not be unit)."""
    axis = np.asarray(axis, float)
    n = np.linalg.norm(axis)
    if n < 1e-12:
        raise ValueError("rotation axis must be non-zero")
    x, y, z = axis / n
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c  # Rodrigues' formula (closed form: this runs in samplers' inner loops)
    return np.array([[c + x * x * t, x * y * t - z * s, x * z * t + y * s],
                     [y * x * t + z * s, c + y * y * t, y * z * t - x * s],
                     [z * x * t - y * s, z * y * t + x * s, c + z * z * t]])


def rotation_between(a, b) -> np.ndarray:
    """(3,3) smallest rotation taking unit vector ``a`` onto unit vector ``b`` (a half turn
    about a perpendicular axis when they are opposite)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
    s, c = float(np.sqrt(axis @ axis)), float(np.clip(a @ b, -1.0, 1.0))
    if s < 1e-9:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return rotation_about(perp, np.pi)
    return rotation_about(axis, np.arctan2(s, c))


def rpy_to_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw (3,) -> (3,3): ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    r, p, y = np.asarray(rpy, float).reshape(3)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def matrix_to_rpy(R) -> np.ndarray:
    """(3,3) -> URDF (roll, pitch, yaw) (3,), inverse of :func:`rpy_to_matrix`."""
    return Rotation.from_matrix(np.asarray(R, float)).as_euler("xyz")


def se2_transform(x: float, y: float, theta: float) -> np.ndarray:
    """Planar (4,4): rotation ``theta`` about world z, translation ``(x, y, 0)``."""
    return make_transform(rotation_about([0, 0, 1], theta), [x, y, 0.0])


def project_se2(T) -> np.ndarray:
    """Closest planar (4,4) to ``T``: keep xy translation, z = 0, pure yaw.

    The yaw is ``atan2`` of the rotated x axis projected onto the xy plane (the rotated
    y axis is used instead when the x axis is nearly vertical).
    """
    T = np.asarray(T, float)
    R = T[:3, :3]
    if np.hypot(R[0, 0], R[1, 0]) > 1e-6:
        yaw = np.arctan2(R[1, 0], R[0, 0])
    else:
        yaw = np.arctan2(-R[0, 1], R[1, 1])
    return se2_transform(T[0, 3], T[1, 3], yaw)


def geodesic_angle(R_a, R_b) -> float:
    """Angle in radians, in [0, pi], of the relative rotation ``R_a^T R_b`` (both (3,3))."""
    R = np.asarray(R_a, float).T @ np.asarray(R_b, float)
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    sin = np.clip(0.5 * np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]), 0.0, 1.0)
    return float(np.arctan2(sin, cos))  # accurate near 0 and pi, unlike arccos alone


def slerp_rotations(R_a, R_b, s) -> np.ndarray:
    """Rotations ``(len(s), 3, 3)`` on the geodesic from ``R_a`` (``s = 0``) to ``R_b``
    (``s = 1``): ``R_a exp(s log(R_a^T R_b))`` (what scipy's ``Slerp`` gives, in closed
    form: skills build their paths with it inside every feasibility check)."""
    R_a, R_b = np.asarray(R_a, float), np.asarray(R_b, float)
    s = np.asarray(s, float).reshape(-1)
    R = R_a.T @ R_b
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    theta = geodesic_angle(np.eye(3), R)
    if theta < 1e-12:
        return np.repeat(R_a[None], len(s), axis=0)
    if np.pi - theta < 1e-6:  # half turn: the axis from the symmetric part
        axis = np.linalg.eigh((R + R.T) / 2)[1][:, -1]
    else:
        axis = w / np.linalg.norm(w)
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    t = s * theta
    rel = np.eye(3) + np.sin(t)[:, None, None] * K + (1.0 - np.cos(t))[:, None, None] * (K @ K)
    return R_a @ rel


def pose_error(T_a, T_b) -> tuple[float, float]:
    """(4,4), (4,4) -> (translation distance in cm, geodesic rotation angle in degrees)."""
    T_a, T_b = np.asarray(T_a, float), np.asarray(T_b, float)
    cm = 100.0 * float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    return cm, float(np.degrees(geodesic_angle(T_a[:3, :3], T_b[:3, :3])))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly (Haar) distributed (3,3) rotation drawn from ``rng``."""
    return Rotation.random(None, rng).as_matrix()


#: Body roll-pitch-yaw (degrees) putting each of a cuboid's six faces down: its -z, +z,
#: +y, -y, +x and -x faces, in this order (the stable poses of a box on a plane).
FACE_DOWN_RPY = [(0, 0, 0), (180, 0, 0), (90, 0, 0), (-90, 0, 0), (0, 90, 0), (0, -90, 0)]
