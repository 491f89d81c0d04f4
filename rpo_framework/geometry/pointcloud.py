"""Point-cloud utilities: sampling, features, normals, planes, boxes, ray contact.

Clouds are (N, 3) float64 arrays in metres. Open3D is reached only via
:func:`rpo_framework.geometry._open3d.import_open3d`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ._open3d import import_open3d
from .se3 import make_transform, transform_points, transform_vectors


def _as_cloud(P) -> np.ndarray:
    P = np.asarray(P, float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"expected points of shape (N, 3), got {P.shape}")
    return P


def _o3d_cloud(P):
    """``P`` (N, 3) as an Open3D point cloud (an Open3D cloud is returned as it is)."""
    o3d = import_open3d()
    if isinstance(P, o3d.geometry.PointCloud):
        return P
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(_as_cloud(P)))


def as_registration_target(P):
    """``P`` (N, 3) converted once for several :func:`~rpo_framework.geometry.icp` calls onto
    the same target (an Open3D point cloud; ``icp`` takes it in place of the array)."""
    return _o3d_cloud(P)


def downsample_uniform(P, n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform random subset (n, 3) of ``P`` (N, 3); with replacement only when N < n."""
    P = _as_cloud(P)
    if len(P) == 0:
        raise ValueError("cannot downsample an empty cloud")
    return P[rng.choice(len(P), size=n, replace=len(P) < n)]


def centered_features(P) -> np.ndarray:
    """The paper's X̄ = (p_i - c) ⊕ c with c the mean: (N, 3) -> (N, 6), (B, N, 3) -> (B, N, 6)."""
    P = np.asarray(P, float)
    c = P.mean(axis=-2, keepdims=True)
    return np.concatenate([P - c, np.broadcast_to(c, P.shape)], axis=-1)


def estimate_normals(P, k: int = 20) -> np.ndarray:
    """Unit normals (N, 3) from Open3D KNN (k neighbours), flipped to point away from the centroid."""
    o3d = import_open3d()
    P = _as_cloud(P)
    pcd = _o3d_cloud(P)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=k))
    N = np.asarray(pcd.normals).copy()
    flip = np.einsum("ij,ij->i", N, P - P.mean(axis=0)) < 0
    N[flip] *= -1
    return N


@dataclass(eq=False)
class Plane:
    """Plane ``normal · x + offset = 0``; ``indices`` (K,) index the inliers of the source cloud."""

    normal: np.ndarray  # (3,) unit, outward
    offset: float  # d in n·x + d = 0
    indices: np.ndarray  # (K,) int
    centroid: np.ndarray  # (3,) mean of the inliers

    def transformed(self, T) -> "Plane":
        """The plane moved by (4,4) ``T`` (indices unchanged)."""
        n = transform_vectors(T, self.normal)
        c = transform_points(T, self.centroid)
        return Plane(n, float(-n @ c), self.indices, c)


def segment_planes(
    P,
    normals=None,
    max_planes: int = 6,
    distance: float = 0.005,
    min_points: int = 30,
    rng_seed: int = 0,
) -> list[Plane]:
    """Iterative RANSAC planes in ``P`` (N, 3), largest first, normals oriented outward.

    Each round runs Open3D ``segment_plane`` on the remaining points, refits the plane to
    its inliers (SVD) and removes them. When ``normals`` (N, 3) are given, inliers whose
    normal is more than 30° off the plane normal (e.g. edge points of a neighbouring face)
    are left for later rounds. Stops after ``max_planes`` or when fewer than
    ``min_points`` points remain or are found.

    Every round runs all 1000 RANSAC iterations (``probability=1.0``): Open3D runs them
    in parallel threads, and its early stop made which ones ran, hence the planes, vary
    from call to call; with all of them the result is the same for the same points and
    ``rng_seed`` (a reproducible heuristic sampler; about 1.5x the time of a call).
    """
    o3d = import_open3d()
    P = _as_cloud(P)
    normals = None if normals is None else np.asarray(normals, float)
    o3d.utility.random.seed(int(rng_seed))
    centre = P.mean(axis=0) if len(P) else np.zeros(3)
    remaining = np.arange(len(P))
    planes: list[Plane] = []
    while len(planes) < max_planes and len(remaining) >= max(min_points, 3):
        model, inl = _o3d_cloud(P[remaining]).segment_plane(distance, 3, 1000, probability=1.0)
        idx = remaining[np.asarray(inl, int)]
        n = np.asarray(model[:3], float) / np.linalg.norm(model[:3])
        if normals is not None:
            idx = idx[np.abs(normals[idx] @ n) > np.cos(np.radians(30.0))]
        if len(idx) < min_points:
            break
        c = P[idx].mean(axis=0)
        n = np.linalg.svd(P[idx] - c, full_matrices=False)[2][-1]
        if n @ (c - centre) < 0:
            n = -n
        planes.append(Plane(n, float(-n @ c), idx, c))
        remaining = np.setdiff1d(remaining, idx, assume_unique=True)
    return planes


def opposite_plane(planes: list[Plane], i: int, angle_tol_deg: float = 20.0) -> int | None:
    """Index of the plane whose normal is most anti-parallel to ``planes[i]``'s, within the tolerance."""
    best, best_dot = None, -np.cos(np.radians(angle_tol_deg))
    for j, plane in enumerate(planes):
        d = float(plane.normal @ planes[i].normal)
        if j != i and d <= best_dot:
            best, best_dot = j, d
    return best


def oriented_bounding_box(P) -> tuple[np.ndarray, np.ndarray]:
    """OBB of ``P`` (N, 3) -> (T_box (4,4) centre/axes, right-handed; extents (3,) full side lengths).

    Fits Open3D's minimal and PCA-based OBBs (their ``robust`` variants for flat or linear
    clouds), drops any that fail or do not contain the points, and keeps the smallest.
    """
    P = _as_cloud(P)
    if len(P) < 4:
        raise ValueError("an oriented bounding box needs at least 4 points")
    pcd, centre = _o3d_cloud(P), P.mean(axis=0)
    sv = np.linalg.svd(P - centre, compute_uv=False)
    robust = bool(sv[-1] <= 1e-9 * max(sv[0], 1e-12))  # degenerate: qhull needs joggling
    tol = 1e-6 + 1e-3 * float(np.ptp(P, axis=0).max())
    best = None
    for method in (pcd.get_minimal_oriented_bounding_box, pcd.get_oriented_bounding_box):
        try:
            box = method(robust=robust)
        except RuntimeError:
            continue
        R, c, e = np.array(box.R, float), np.array(box.center, float), np.array(box.extent, float)
        if np.any(np.abs((P - c) @ R) > e / 2 + tol):
            continue
        key = (float(np.prod(e)), float(e.sum()))
        if best is None or key < best[0]:
            best = (key, R, c, e)
    if best is None:
        raise ValueError("cannot fit an oriented bounding box to this cloud")
    _, R, c, e = best
    if np.linalg.det(R) < 0:
        R[:, 2] *= -1
    return make_transform(R, c), e


def box_surface_points(T_box, extents, spacing: float) -> np.ndarray:
    """Grid points (M, 3) with ~``spacing`` pitch on the 6 faces of a box (pose (4,4), extents (3,))."""
    e = np.asarray(extents, float)
    faces = []
    for a in range(3):
        b, c = [k for k in range(3) if k != a]
        u = np.linspace(-e[b] / 2, e[b] / 2, max(2, int(np.ceil(e[b] / spacing)) + 1))
        v = np.linspace(-e[c] / 2, e[c] / 2, max(2, int(np.ceil(e[c] / spacing)) + 1))
        U, V = np.meshgrid(u, v, indexing="ij")
        for s in (-1.0, 1.0):
            F = np.zeros((U.size, 3))
            F[:, a], F[:, b], F[:, c] = s * e[a] / 2, U.ravel(), V.ravel()
            faces.append(F)
    return transform_points(T_box, np.concatenate(faces))


def nearest_along_ray(P, origin, direction, max_dist: float = 0.1, step: float = 0.001):
    """Contact refinement: the cloud point (3,) closest to the line ``origin + t·direction``.

    Samples ``t`` in [-max_dist, max_dist] every ``step``, queries the nearest cloud point of
    each sample (cKDTree) and returns the one at minimum distance; None for an empty cloud.
    """
    P = np.asarray(P, float).reshape(-1, 3)
    if len(P) == 0:
        return None
    d = np.asarray(direction, float)
    if np.linalg.norm(d) < 1e-12:
        raise ValueError("ray direction must be non-zero")
    t = np.arange(-max_dist, max_dist + step / 2, step)
    samples = np.asarray(origin, float) + t[:, None] * (d / np.linalg.norm(d))
    dist, idx = cKDTree(P).query(samples)
    return P[idx[np.argmin(dist)]].copy()


@dataclass(eq=False)
class ObjectSurface:
    """An object cloud with per-point outward normals, its segmented faces, and which points
    lie on one (:func:`object_surface`)."""

    points: np.ndarray  # (N, 3)
    normals: np.ndarray  # (N, 3) unit, outward; a face's points carry the face's normal
    planes: list[Plane]
    on_face: np.ndarray  # (N,) bool
    _tree: cKDTree | None = None

    def nearest(self, query, max_distance: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
        """Distances (M,) and indices (M,) of the surface points nearest ``query`` (M, 3);
        beyond ``max_distance`` the distance is ``inf`` and the index ``len(points)``."""
        if self._tree is None:
            self._tree = cKDTree(self.points)
        return self._tree.query(np.asarray(query, float).reshape(-1, 3), distance_upper_bound=max_distance)


def plane_noise(P, planes: list[Plane]) -> float:
    """RMS distance (m) of the planes' inliers in ``P`` to their planes: about 0.1 mm on a
    noise-free scan, about 2 mm under the task schema's default depth noise."""
    res = [P[pl.indices] @ pl.normal + pl.offset for pl in planes]
    res = np.concatenate(res) if res else np.zeros(0)
    return float(np.sqrt(np.mean(res ** 2))) if len(res) else 0.0


#: Neighbours of a point (on its own plane) whose local plane gives :func:`point_scatter`.
SCATTER_NEIGHBOURS = 12
#: :func:`plane_fit` takes a plane's scatter for depth noise when the point scatter is at
#: least this share of it (noisy cuboids: 0.9-0.96; clean cylinders and bottles: 0.25-0.35).
NOISE_SHARE = 0.5


def point_scatter(P, planes: list[Plane], k: int = SCATTER_NEIGHBOURS) -> float:
    """RMS distance (m) of the planes' inliers to the plane of their ``k`` nearest fellow
    inliers, corrected for that fit (``sqrt(k / (k - 3))``): the cloud's noise at the scale
    of a few millimetres. Depth noise scatters points as much there as over a whole face; a
    curved surface cut into planes (a cylinder's or a bottle's side) is smooth there and
    scatters only over the face (:func:`plane_noise`)."""
    sq, n = 0.0, 0
    for pl in planes:
        Q = P[pl.indices]
        if len(Q) < k:
            continue
        _, nb = cKDTree(Q).query(Q, k=k)
        N = Q[nb] - Q[nb].mean(axis=1, keepdims=True)
        smallest = np.linalg.svd(N, compute_uv=False)[:, 2]
        sq += float(np.sum(smallest ** 2)) / (k - 3)
        n += len(Q)
    return float(np.sqrt(sq / n)) if n else 0.0


def plane_fit(P, planes: list[Plane], distance: float = 0.005) -> float:
    """Share of the points of ``P`` the ``planes`` explain.

    On a clean cloud that is the planes' inliers (:func:`segment_planes`: within
    ``distance`` and a normal within 30 degrees). On a noisy one (inliers scattered with an
    RMS over a third of ``distance``, :func:`plane_noise`, and as much at the scale of a few
    millimetres, :func:`point_scatter`) the per-point normals are noise and the inlier band
    is too narrow, so a point counts when it lies within three times that RMS of a plane,
    whatever its normal: a cuboid scanned with depth noise is still a cuboid (its planes are
    found within 1-3 degrees and a millimetre), not a cloud to replace by its bounding box,
    which the noise inflates by 1-4 cm. A clean curved cloud, whose planes scatter as widely
    but smoothly, is judged by its inliers as a clean one (a bottle's side is no face)."""
    P = _as_cloud(P)
    if not len(P) or not planes:
        return 0.0
    rms = plane_noise(P, planes)
    if 3.0 * rms <= distance or point_scatter(P, planes) < NOISE_SHARE * rms:
        return sum(len(p.indices) for p in planes) / len(P)
    d = np.min(np.abs(P @ np.array([pl.normal for pl in planes]).T + np.array([pl.offset for pl in planes])), axis=1)
    return float(np.mean(d <= 3.0 * rms))


def _planes_explain(P, planes: list[Plane], plane_fit_min: float) -> bool:
    return len(planes) >= 4 and plane_fit(P, planes) >= plane_fit_min


def cloud_faces(P, plane_fit_min: float = 0.85) -> list[Plane]:
    """The planar faces of an object cloud ``P`` (N, 3), inliers indexing ``P``, when planes
    explain it as :func:`object_surface` asks (at least four, :func:`plane_fit` at least
    ``plane_fit_min``); an empty list for clouds they do not (cylinders, bottles)."""
    pts = _as_cloud(P)
    planes = segment_planes(pts, estimate_normals(pts))
    return planes if _planes_explain(pts, planes, plane_fit_min) else []


def object_surface(P, plane_fit_min: float = 0.85) -> ObjectSurface:
    """Normals and faces of an object cloud ``P`` (N, 3): Open3D normals, planes segmented on
    them (:func:`segment_planes`), each face's points given the face's normal (more accurate
    than per-point estimates near edges). A cloud that planes explain less than
    ``plane_fit_min`` of (:func:`plane_fit`, which allows for depth noise), or with fewer than
    four planes (a cylinder, a bottle), is replaced by points on its oriented bounding box,
    as the paper's baseline does."""
    pts = _as_cloud(P)
    normals = estimate_normals(pts)
    planes = segment_planes(pts, normals)
    if not _planes_explain(pts, planes, plane_fit_min):
        T_box, ext = oriented_bounding_box(pts)
        pts = box_surface_points(T_box, ext, spacing=0.004)
        normals = estimate_normals(pts)
        planes = segment_planes(pts, normals)
    on_face = np.zeros(len(pts), bool)
    for pl in planes:
        normals[pl.indices] = pl.normal
        on_face[pl.indices] = True
    return ObjectSurface(pts, normals, planes, on_face)


def with_support_face(surface: ObjectSurface, spacing: float = 0.004, max_deg: float = 10.0) -> ObjectSurface:
    """``surface`` of an object observed resting on a horizontal surface, with the face it
    rests on added when no face of it points down within ``max_deg``: cameras above never
    see that face, yet a turn that puts it down, or a palm that lands on it after a flip,
    needs it. The face lies in the plane of the cloud's lowest point, normal ``-z``, and
    covers the cloud's footprint (every point dropped onto that plane, ``spacing`` apart:
    exact for prisms, a bound for objects narrower below)."""
    pts = surface.points
    if len(pts) < 10 or any(pl.normal[2] < -np.cos(np.radians(max_deg)) for pl in surface.planes):
        return surface
    z0 = float(pts[:, 2].min())
    dropped = np.column_stack([pts[:, :2], np.full(len(pts), z0)])
    face = np.asarray(_o3d_cloud(dropped).voxel_down_sample(spacing).points)
    down = np.array([0.0, 0.0, -1.0])
    idx = np.arange(len(pts), len(pts) + len(face))
    plane = Plane(down, z0, idx, face.mean(axis=0))  # -z . x + z0 = 0 on the plane
    return ObjectSurface(np.vstack([pts, face]), np.vstack([surface.normals, np.tile(down, (len(face), 1))]),
                         [*surface.planes, plane], np.concatenate([surface.on_face, np.ones(len(face), bool)]))
