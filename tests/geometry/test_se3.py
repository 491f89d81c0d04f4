import numpy as np
import pytest

from rpo_framework.geometry import (
    compose,
    from_pose7,
    geodesic_angle,
    invert,
    make_transform,
    matrix_to_quat,
    matrix_to_rpy,
    pose_error,
    project_se2,
    quat_to_matrix,
    random_rotation,
    rotation_about,
    rpy_to_matrix,
    se2_transform,
    to_pose7,
    transform_points,
    transform_vectors,
)


def _random_T(rng):
    return make_transform(random_rotation(rng), rng.uniform(-1, 1, 3))


def test_random_rotation_is_proper():
    R = random_rotation(np.random.default_rng(0))
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)


def test_pose7_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(20):
        T = _random_T(rng)
        v = to_pose7(T)
        assert v.shape == (7,) and v[6] >= 0 and np.isclose(np.linalg.norm(v[3:]), 1.0)
        assert np.allclose(from_pose7(v), T)
        assert np.allclose(to_pose7(from_pose7(v)), v)


def test_pose7_xyzw_order_and_normalisation():
    # 90 deg about z: q = (0, 0, sin 45, cos 45) in xyzw, given unnormalised and with w < 0
    T = from_pose7([1, 2, 3, 0, 0, -2, -2])
    assert np.allclose(T[:3, :3], rotation_about([0, 0, 1], np.pi / 2))
    assert np.allclose(T[:3, 3], [1, 2, 3])
    assert np.allclose(matrix_to_quat(T[:3, :3]), [0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    assert np.allclose(quat_to_matrix([0, 0, 0, 5]), np.eye(3))
    with pytest.raises(ValueError):
        from_pose7([0, 0, 0, 0, 0, 0, 0])


def test_invert_compose_identity_and_order():
    rng = np.random.default_rng(2)
    A, B, C = (_random_T(rng) for _ in range(3))
    assert np.allclose(compose(invert(A), A), np.eye(4))
    assert np.allclose(compose(A, invert(A)), np.eye(4))
    assert np.allclose(compose(A, B, C), A @ B @ C)
    assert np.allclose(compose(), np.eye(4))
    assert np.allclose(invert(compose(A, B)), compose(invert(B), invert(A)))


def test_transform_points_and_vectors():
    rng = np.random.default_rng(3)
    T = _random_T(rng)
    P = rng.normal(size=(10, 3))
    H = np.c_[P, np.ones(10)] @ T.T
    assert np.allclose(transform_points(T, P), H[:, :3])
    assert np.allclose(transform_points(T, P[0]), H[0, :3])
    assert np.allclose(transform_vectors(T, P), P @ T[:3, :3].T)


def test_rpy_round_trip_and_urdf_convention():
    rng = np.random.default_rng(4)
    for _ in range(20):
        rpy = rng.uniform([-np.pi, -np.pi / 2 + 0.1, -np.pi], [np.pi, np.pi / 2 - 0.1, np.pi])
        assert np.allclose(matrix_to_rpy(rpy_to_matrix(rpy)), rpy)
    r, p, y = 0.3, -0.4, 1.1
    Rx, Ry, Rz = (rotation_about(ax, a) for ax, a in (([1, 0, 0], r), ([0, 1, 0], p), ([0, 0, 1], y)))
    assert np.allclose(rpy_to_matrix([r, p, y]), Rz @ Ry @ Rx)


def test_project_se2():
    T = se2_transform(0.3, -0.2, 2.5)
    assert np.allclose(project_se2(T), T)
    assert np.allclose(T[:3, :3], rotation_about([0, 0, 1], 2.5)) and T[2, 3] == 0
    # A tilt about the x axis plus a z offset projects away; yaw and xy stay.
    tilted = compose(T, make_transform(rotation_about([1, 0, 0], 0.4), [0, 0, 0.5]))
    tilted[:3, 3] = [0.3, -0.2, 0.7]
    assert np.allclose(project_se2(tilted), T)
    # x axis pointing straight up: yaw falls back to the y axis.
    up = make_transform(rotation_about([0, 0, 1], 0.7) @ rotation_about([0, 1, 0], -np.pi / 2))
    assert np.allclose(project_se2(up), se2_transform(0, 0, 0.7))


def test_geodesic_angle_and_pose_error():
    rng = np.random.default_rng(5)
    R = random_rotation(rng)
    for angle in (0.0, 1e-6, 0.5, 2.0, np.pi):
        Q = R @ rotation_about(rng.normal(size=3), angle)
        assert np.isclose(geodesic_angle(R, Q), angle, atol=1e-9)
    assert geodesic_angle(R, R) == pytest.approx(0.0, abs=1e-12)
    Ta = make_transform(np.eye(3), [0, 0, 0])
    Tb = make_transform(rotation_about([1, 1, 0], np.radians(30)), [0.03, 0.04, 0])
    cm, deg = pose_error(Ta, Tb)
    assert cm == pytest.approx(5.0) and deg == pytest.approx(30.0)


def test_closed_forms_match_scipy():
    from scipy.spatial.transform import Rotation, Slerp

    from rpo_framework.geometry import rpy_to_matrix, slerp_rotations

    rng = np.random.default_rng(11)
    s = np.linspace(0.0, 1.0, 6)
    for i in range(50):
        axis, angle = rng.normal(size=3), rng.uniform(-7, 7)
        assert np.allclose(rotation_about(axis, angle),
                           Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix(), atol=1e-12)
        rpy = rng.uniform(-4, 4, 3)
        assert np.allclose(rpy_to_matrix(rpy), Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-12)
        A, B = random_rotation(rng), random_rotation(rng)
        ref = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([A, B])))(s).as_matrix()
        assert np.allclose(slerp_rotations(A, B, s), ref, atol=1e-9)
    A = random_rotation(rng)
    assert np.allclose(slerp_rotations(A, A, s), A)  # no rotation
    B = A @ rotation_about([0.3, -1, 0.2], np.pi)  # a half turn: ends and constant speed
    path = slerp_rotations(A, B, s)
    assert np.allclose(path[0], A) and np.allclose(path[-1], B, atol=1e-6)
    steps = [geodesic_angle(path[k], path[k + 1]) for k in range(len(s) - 1)]
    assert np.allclose(steps, np.pi / 5, atol=1e-6)
