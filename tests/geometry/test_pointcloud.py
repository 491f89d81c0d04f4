import numpy as np
import pytest

from rpo_framework.geometry import (
    box_surface_points,
    centered_features,
    downsample_uniform,
    estimate_normals,
    make_transform,
    nearest_along_ray,
    object_surface,
    opposite_plane,
    oriented_bounding_box,
    random_rotation,
    segment_planes,
    transform_points,
    with_support_face,
)

EXTENTS = np.array([0.08, 0.05, 0.12])


def box_cloud(rng, n=2000, extents=EXTENTS):
    """n points uniformly on the faces of an axis-aligned box centred at the origin."""
    e = np.asarray(extents)
    areas = np.array([e[1] * e[2], e[0] * e[2], e[0] * e[1]])
    axis = rng.choice(3, size=n, p=areas / areas.sum())
    P = rng.uniform(-e / 2, e / 2, size=(n, 3))
    P[np.arange(n), axis] = rng.choice([-1, 1], size=n) * e[axis] / 2
    return P


@pytest.fixture
def posed_box():
    rng = np.random.default_rng(0)
    T = make_transform(random_rotation(rng), [0.4, -0.1, 0.2])
    return T, transform_points(T, box_cloud(rng))


def test_downsample_uniform():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(500, 3))
    D = downsample_uniform(P, 100, rng)
    assert D.shape == (100, 3) and len(np.unique(D, axis=0)) == 100
    assert all((P == d).all(axis=1).any() for d in D)
    assert downsample_uniform(P[:10], 50, rng).shape == (50, 3)
    with pytest.raises(ValueError):
        downsample_uniform(np.zeros((0, 3)), 5, rng)


def test_centered_features():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(40, 3)) + [1, 2, 3]
    X = centered_features(P)
    assert X.shape == (40, 6)
    assert np.allclose(X[:, :3].mean(axis=0), 0) and np.allclose(X[:, 3:], P.mean(axis=0))
    assert np.allclose(X[:, :3] + X[:, 3:], P)
    B = centered_features(rng.normal(size=(4, 40, 3)))
    assert B.shape == (4, 40, 6) and np.allclose(B[:, :, :3].mean(axis=1), 0)


def test_estimate_normals_point_outward(posed_box):
    T, P = posed_box
    N = estimate_normals(P, k=20)
    assert N.shape == P.shape and np.allclose(np.linalg.norm(N, axis=1), 1)
    # In the box frame the true normal of a face point is ±axis of its face.
    Q = transform_points(np.linalg.inv(T), P)
    face = np.argmax(np.abs(Q) / EXTENTS, axis=1)
    true = np.zeros_like(Q)
    true[np.arange(len(Q)), face] = np.sign(Q[np.arange(len(Q)), face])
    cos = np.einsum("ij,ij->i", N @ T[:3, :3], true)
    assert np.all(cos > 0)  # every normal points outward
    # Away from the edges (where KNN neighbourhoods straddle two faces) normals are accurate.
    edge_gap = np.abs(np.abs(Q) - EXTENTS / 2)
    edge_gap[np.arange(len(Q)), face] = np.inf
    interior = edge_gap.min(axis=1) > 0.015
    assert interior.sum() > 500 and np.all(cos[interior] > np.cos(np.radians(5)))


def test_segment_planes_finds_six_faces(posed_box):
    T, P = posed_box
    planes = segment_planes(P, normals=estimate_normals(P))
    assert len(planes) == 6
    axes = np.concatenate([T[:3, :3].T, -T[:3, :3].T])  # ±box axes in world frame
    matched = []
    for pl in planes:
        cos = axes @ pl.normal
        j = int(np.argmax(cos))
        assert np.degrees(np.arccos(min(cos[j], 1.0))) < 3.0
        assert abs(pl.normal @ pl.centroid + pl.offset) < 1e-9
        assert np.all(np.abs(P[pl.indices] @ pl.normal + pl.offset) < 0.006)
        matched.append(j)
    assert sorted(matched) == list(range(6))
    for i, pl in enumerate(planes):
        j = opposite_plane(planes, i)
        assert j is not None and matched[j] == (matched[i] + 3) % 6
    # Moving a plane with the cloud keeps it consistent.
    M = make_transform(random_rotation(np.random.default_rng(3)), [1, 2, 3])
    moved = planes[0].transformed(M)
    Pm = transform_points(M, P[planes[0].indices])
    assert np.allclose(Pm @ moved.normal + moved.offset, P[planes[0].indices] @ planes[0].normal + planes[0].offset)
    assert moved.indices is planes[0].indices


def test_opposite_plane_none_without_antiparallel(posed_box):
    _, P = posed_box
    planes = segment_planes(P, max_planes=6)
    keep = [pl for pl in planes if pl.normal @ planes[0].normal > -0.5]
    assert opposite_plane(keep, 0) is None


def test_oriented_bounding_box_and_surface_points(posed_box):
    T, P = posed_box
    T_box, ext = oriented_bounding_box(P)
    assert np.allclose(np.sort(ext), np.sort(EXTENTS), atol=3e-3)
    assert np.allclose(T_box[:3, 3], T[:3, 3], atol=3e-3)
    assert np.isclose(np.linalg.det(T_box[:3, :3]), 1.0)
    S = box_surface_points(T_box, ext, 0.01)
    Q = np.abs(transform_points(np.linalg.inv(T_box), S))
    assert np.all(Q <= ext / 2 + 1e-9)
    assert np.all(np.any(np.isclose(Q, ext / 2), axis=1))  # every point lies on a face
    assert len(S) >= 2 * (9 * 6 + 9 * 13 + 6 * 13)


def test_oriented_bounding_box_flat_cloud():
    P = np.random.default_rng(2).uniform(size=(200, 3)) * [0.1, 0.06, 0.0]
    T_box, ext = oriented_bounding_box(P)
    assert np.sort(ext)[0] < 1e-6 and np.all(np.sort(ext)[1:] > 0.05)
    Q = transform_points(np.linalg.inv(T_box), P)
    assert np.all(np.abs(Q) <= ext / 2 + 1e-4)


def test_nearest_along_ray(posed_box):
    T, P = posed_box
    # A ray in the box frame along +x through (0, 0.005, 0.01), starting outside (x = 0.1).
    origin = transform_points(T, [0.1, 0.005, 0.01])
    direction = T[:3, :3] @ [-1.0, 0, 0]
    hit = nearest_along_ray(P, origin, direction, max_dist=0.1, step=0.001)
    q = transform_points(np.linalg.inv(T), hit)
    assert q[0] == pytest.approx(0.04, abs=1e-9)  # on the +x face
    assert np.hypot(q[1] - 0.005, q[2] - 0.01) < 0.006
    # Reversed direction also reaches it (both directions are walked).
    hit2 = nearest_along_ray(P, origin, -direction)
    assert np.allclose(hit, hit2)
    assert nearest_along_ray(np.zeros((0, 3)), origin, direction) is None


def test_support_face_adds_the_unseen_bottom():
    """A box seen from above (no bottom face) resting at z = 0.1 gets its bottom: normal -z,
    in the plane of the lowest point, covering the footprint; a cloud that has a downward
    face already is left as it is."""
    rng = np.random.default_rng(3)
    P = box_cloud(rng) + [0.4, 0.0, 0.1 + EXTENTS[2] / 2]
    seen = P[P[:, 2] > 0.1 + 1e-6]  # no point of the bottom face
    surf = object_surface(seen)
    assert not any(pl.normal[2] < -0.98 for pl in surf.planes)
    full = with_support_face(surf)
    bottom = full.planes[-1]
    np.testing.assert_allclose(bottom.normal, [0, 0, -1])
    face = full.points[bottom.indices]
    assert face[:, 2] == pytest.approx(seen[:, 2].min()) and len(full.points) == len(surf.points) + len(face)
    np.testing.assert_allclose(face[:, :2].min(0), [0.4 - EXTENTS[0] / 2, -EXTENTS[1] / 2], atol=0.004)
    np.testing.assert_allclose(face[:, :2].max(0), [0.4 + EXTENTS[0] / 2, EXTENTS[1] / 2], atol=0.004)
    assert np.all(full.normals[bottom.indices] == [0, 0, -1]) and full.on_face[bottom.indices].all()
    assert with_support_face(full) is full


def test_object_surface_keeps_the_planes_of_a_noisy_box(posed_box):
    """Depth noise of a few millimetres (the task schema's default model gives about 2 mm
    RMS) makes the per-point normals unreliable, so fewer points pass the planes' inlier
    test; the box is still explained by its planes (found within a few degrees and a
    millimetre) and kept, not replaced by a bounding box the noise inflates. A clean cloud
    is judged exactly as before: by the inliers alone."""
    from rpo_framework.geometry import plane_fit, plane_noise

    T, P = posed_box
    rng = np.random.default_rng(5)
    noisy = P + rng.normal(0.0, 0.0025, P.shape)
    normals = estimate_normals(noisy)
    planes = segment_planes(noisy, normals)
    inliers = sum(len(pl.indices) for pl in planes) / len(noisy)
    assert plane_noise(noisy, planes) > 0.0017 and inliers < 0.85  # the inlier test alone rejects it
    assert plane_fit(noisy, planes) > 0.95
    surf = object_surface(noisy)
    assert len(surf.points) == len(noisy) and np.array_equal(surf.points, noisy)  # the cloud, not an OBB
    axes = T[:3, :3].T
    for pl in surf.planes:  # each plane within 3 degrees of a face of the true box
        assert np.max(np.abs(axes @ pl.normal)) > np.cos(np.radians(3.0))

    clean_planes = segment_planes(P, estimate_normals(P))
    assert plane_noise(P, clean_planes) < 0.001  # far below a third of the 5 mm band
    assert plane_fit(P, clean_planes) == sum(len(pl.indices) for pl in clean_planes) / len(P)
    # a cloud that is not a box: noisy points of a sphere are explained by no six planes
    S = rng.normal(size=(1500, 3))
    S = 0.05 * S / np.linalg.norm(S, axis=1, keepdims=True) + rng.normal(0.0, 0.0025, (1500, 3))
    assert not np.array_equal(object_surface(S).points, S)


def test_a_clean_bottle_is_no_set_of_faces_though_its_planes_scatter_like_noise():
    """A bottle's side cut into planes scatters about 2 mm from them, as depth noise on a
    box does, but smoothly: at the scale of a few millimetres its points lie on a surface
    (point_scatter well under half of plane_noise), so it is judged by the planes' inliers
    and replaced by its bounding box, as before depth noise was allowed for. A noisy box
    scatters as much at that scale as over its faces and keeps them."""
    import trimesh

    from rpo_framework.geometry import cloud_faces, plane_fit, plane_noise, point_scatter
    from rpo_framework.scene import Bottle, object_mesh

    mesh = object_mesh(Bottle(type="bottle", radius=0.03, height=0.1364, neck_radius=0.0133, neck_height=0.0356))
    pts, _ = trimesh.sample.sample_surface_even(mesh, 4000, seed=1)
    P = np.asarray(pts)[np.asarray(pts)[:, 2] > mesh.bounds[0, 2] + 1e-4] + [0.4, 0.0, 0.17]  # the bottom unseen
    planes = segment_planes(P, estimate_normals(P))
    assert len(planes) >= 4 and plane_noise(P, planes) > 0.005 / 3  # scattered like noise over the planes
    assert point_scatter(P, planes) < 0.5 * plane_noise(P, planes)
    assert plane_fit(P, planes) < 0.85 and cloud_faces(P) == []
    assert not np.array_equal(object_surface(P).points, P)  # its bounding box

    rng = np.random.default_rng(5)
    box = box_cloud(rng) + rng.normal(0.0, 0.0025, (2000, 3))
    box_planes = segment_planes(box, estimate_normals(box))
    assert point_scatter(box, box_planes) > 0.8 * plane_noise(box, box_planes)
    assert len(cloud_faces(box)) >= 4
