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
    return Rotation.from_rotvec(axis / n * angle).as_matrix()


def rotation_between(a, b) -> np.ndarray:
    """(3,3) smallest rotation taking unit vector ``a`` onto unit vector ``b`` (a half turn
    about a perpendicular axis when they are opposite)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.clip(a @ b, -1.0, 1.0))
    if s < 1e-9:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return rotation_about(perp, np.pi)
    return rotation_about(axis, np.arctan2(s, c))


def rpy_to_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw (3,) -> (3,3): ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    return Rotation.from_euler("xyz", np.asarray(rpy, float)).as_matrix()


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
