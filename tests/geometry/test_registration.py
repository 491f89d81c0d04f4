import numpy as np
import pytest

from rpo_framework.geometry import (
    RegistrationResult,
    compose,
    icp,
    make_transform,
    pose_error,
    rotation_about,
    transform_points,
)


def box_cloud(rng, n=2000, extents=(0.08, 0.05, 0.12)):
    """n points uniformly on the faces of an axis-aligned box centred at the origin."""
    e = np.asarray(extents)
    areas = np.array([e[1] * e[2], e[0] * e[2], e[0] * e[1]])
    axis = rng.choice(3, size=n, p=areas / areas.sum())
    P = rng.uniform(-e / 2, e / 2, size=(n, 3))
    P[np.arange(n), axis] = rng.choice([-1, 1], size=n) * e[axis] / 2
    return P


@pytest.mark.parametrize("resample", [False, True])
def test_icp_recovers_known_transform(resample):
    """~10° rotation and ~2 cm translation of a 0.08 x 0.05 x 0.12 m box surface cloud."""
    rng = np.random.default_rng(0)
    place = make_transform(p=[0.02, 0.0, 0.01])
    source = transform_points(place, box_cloud(rng))
    T_true = make_transform(rotation_about([0.3, -0.5, 1.0], np.radians(10)), [0.015, -0.01, 0.008])
    if resample:  # an independent, denser sample of the same box surface
        target = transform_points(compose(T_true, place), box_cloud(rng, n=4000))
    else:  # the same points, moved, shuffled and with 0.5 mm noise
        target = rng.permutation(transform_points(T_true, source) + rng.normal(scale=5e-4, size=source.shape))
    res = icp(source, target, max_correspondence_distance=0.03)
    assert isinstance(res, RegistrationResult) and res.transform.shape == (4, 4)
    cm, deg = pose_error(res.transform, T_true)
    assert deg < 1.0 and cm < 0.2
    assert res.fitness > 0.95 and res.inlier_rmse < 0.003


def test_icp_identity_on_identical_clouds():
    P = box_cloud(np.random.default_rng(1), n=500)
    res = icp(P, P)
    assert np.allclose(res.transform, np.eye(4), atol=1e-6)
    assert res.fitness == 1.0 and res.inlier_rmse < 1e-9
