"""Simulated RGB-D perception, independent of any simulator.

A backend renders, for each :class:`CameraModel`, a metric depth image (metres along the
optical axis) and an integer label image (its own segmentation ids); this module turns
them into world-frame points, adds the depth noise of
:class:`rpo_framework.task_settings.NoiseSettings`, fuses the cameras per segment and builds the
:class:`rpo_framework.interfaces.Observation`.

Camera frames follow OpenGL (the convention of pybullet's and SAPIEN's renderers): the
camera looks along its ``-z`` axis with ``+y`` up in the image. Pixel ``(row v, col u)``
covers ``[u, u+1) x [v, v+1)`` in continuous image coordinates (v down); a renderer
samples it at ``(u, v) + pixel_offset``: the centre ``(0.5, 0.5)`` for an exact
rasteriser, ``(0, 1)`` for pybullet's TinyRenderer (measured: with that offset a rendered
box back-projects onto its faces within 10 micrometres).

The default rig (:func:`default_cameras`) has four cameras beyond the table's corners,
0.9 m (horizontally) from one shared focal point at (0.35, 0, 0.15) and 0.75 m above the
floor (0.65 m above the table), at azimuths 45, 135, -135 and -45 deg. Measured with the
arms at home (640 x 480): a 4 cm cube anywhere with x in [0.25, 0.6] and |y| <= 0.45 is
seen by all four cameras (at least 40 pixels each, fewest in the far corners), a 15 cm
cube everywhere from x = 0.2; a small object closer than ~0.25 m to the robot's front is
hidden from the rear cameras by the robot's own body and shoulders.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .geometry import downsample_uniform
from .interfaces import Observation
from .robot import robot_config

#: Voxel size (metres) of the fused dense object cloud.
OBJECT_VOXEL = 0.003
#: Voxel size (metres) of the fused surface clouds (flat and large: a coarser grid).
SURFACE_VOXEL = 0.01


# ------------------------------------------------------------------------------ cameras


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera with square pixels and a vertical field of view.

    Attributes:
        name: label used in observations (``"front_left"`` ...).
        eye, target, up: world position, the point it looks at, and the up hint.
        width, height: image size in pixels.
        fov_deg: vertical field of view in degrees.
        znear, zfar: clipping planes (metres); depth buffers are nonlinear between them.
    """

    name: str
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    width: int = 640
    height: int = 480
    fov_deg: float = 60.0
    znear: float = 0.01
    zfar: float = 10.0

    # ------------------------------------------------------------------ matrices

    @functools.cached_property
    def pose(self) -> np.ndarray:
        """Camera-to-world (4x4), OpenGL axes: x right, y up, looking along -z."""
        eye, target, up = (np.asarray(v, float) for v in (self.eye, self.target, self.up))
        f = target - eye
        f /= np.linalg.norm(f)
        s = np.cross(f, up)
        if np.linalg.norm(s) < 1e-9:
            raise ValueError(f"camera {self.name}: up vector is parallel to the viewing direction")
        s /= np.linalg.norm(s)
        u = np.cross(s, f)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = s, u, -f, eye
        return T

    @functools.cached_property
    def view_matrix(self) -> np.ndarray:
        """World-to-camera (4x4), the OpenGL view matrix."""
        T = self.pose
        V = np.eye(4)
        V[:3, :3] = T[:3, :3].T
        V[:3, 3] = -T[:3, :3].T @ T[:3, 3]
        return V

    @functools.cached_property
    def projection_matrix(self) -> np.ndarray:
        """OpenGL perspective projection (4x4) for this camera's fov, aspect and clip planes."""
        f = 1.0 / np.tan(np.radians(self.fov_deg) / 2)
        n, fa = self.znear, self.zfar
        P = np.zeros((4, 4))
        P[0, 0] = f * self.height / self.width
        P[1, 1] = f
        P[2, 2] = (fa + n) / (n - fa)
        P[2, 3] = 2 * fa * n / (n - fa)
        P[3, 2] = -1.0
        return P

    @property
    def gl_view(self) -> list[float]:
        """View matrix as 16 floats, column-major (what OpenGL-style renderers take)."""
        return self.view_matrix.T.ravel().tolist()

    @property
    def gl_projection(self) -> list[float]:
        """Projection matrix as 16 floats, column-major."""
        return self.projection_matrix.T.ravel().tolist()

    @functools.cached_property
    def intrinsics(self) -> np.ndarray:
        """The 3x3 pinhole matrix K (pixels; image v axis pointing down)."""
        fy = (self.height / 2) / np.tan(np.radians(self.fov_deg) / 2)
        return np.array([[fy, 0.0, self.width / 2], [0.0, fy, self.height / 2], [0.0, 0.0, 1.0]])

    # ------------------------------------------------------------------ depth

    def depth_from_buffer(self, buffer: np.ndarray) -> np.ndarray:
        """Metric depth (metres along the optical axis) from an OpenGL depth buffer in [0, 1]."""
        d = np.asarray(buffer, np.float64)
        n, f = self.znear, self.zfar
        return f * n / (f - (f - n) * d)

    def backproject(self, u: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """World points (K, 3) of pixel coordinates ``u`` (column), ``v`` (row) at metric depth ``z``.

        ``u``, ``v`` are continuous image coordinates (see the module notes on where a
        renderer samples a pixel).
        """
        K = self.intrinsics
        x = (u - K[0, 2]) / K[0, 0] * z
        y = -(v - K[1, 2]) / K[1, 1] * z
        pc = np.stack([x, y, -z], axis=1)
        T = self.pose
        return pc @ T[:3, :3].T + T[:3, 3]

    def resized(self, width: int, height: int) -> "CameraModel":
        return CameraModel(self.name, self.eye, self.target, self.up, int(width), int(height),
                           self.fov_deg, self.znear, self.zfar)


def default_cameras(width: int | None = None, height: int | None = None, fov_deg: float | None = None,
                    znear: float | None = None, zfar: float | None = None) -> list[CameraModel]:
    """The four-camera rig of the robot configuration (``cameras`` in ``yumi_palms.yaml``).

    Cameras sit at horizontal distance ``distance`` from the shared ``focal_point`` at the
    azimuths ``azimuths_deg`` (45 deg off the table's axes: beyond its corners) and at
    height ``eye_z``, all looking at the focal point. Arguments left ``None`` take the
    configuration's values (640 x 480, 60 deg).
    """
    cfg = robot_config()["cameras"]
    return list(_rig(int(width or cfg["width"]), int(height or cfg["height"]), float(fov_deg or cfg["fov_deg"]),
                     float(znear if znear is not None else cfg["znear"]),
                     float(zfar if zfar is not None else cfg["zfar"])))


@functools.lru_cache(maxsize=16)
def _rig(width: int, height: int, fov_deg: float, znear: float, zfar: float) -> tuple[CameraModel, ...]:
    cfg = robot_config()["cameras"]
    focal = np.asarray(cfg["focal_point"], float)
    cams = []
    for name, az in zip(cfg["names"], cfg["azimuths_deg"]):
        a = np.radians(az)
        eye = focal + np.array([cfg["distance"] * np.cos(a), cfg["distance"] * np.sin(a), 0.0])
        eye[2] = cfg["eye_z"]
        cams.append(CameraModel(name, tuple(float(v) for v in eye), tuple(float(v) for v in focal), (0.0, 0.0, 1.0),
                                width, height, fov_deg, znear, zfar))
    return tuple(cams)


def report_camera() -> CameraModel:
    """A single overview camera for pictures (front, above, looking at the workspace)."""
    cfg = robot_config()["cameras"]["report"]
    return CameraModel("report", tuple(cfg["eye"]), tuple(cfg["target"]), (0.0, 0.0, 1.0),
                       fov_deg=float(cfg["fov_deg"]))


# -------------------------------------------------------------------------------- noise


def _noise_enabled(noise: Any) -> bool:
    return noise is not None and bool(getattr(noise, "enabled", False))


def depth_to_points(camera: CameraModel, depth: np.ndarray, mask: np.ndarray, noise: Any = None,
                    rng: np.random.Generator | None = None, stride: int = 1,
                    pixel_offset: tuple[float, float] = (0.5, 0.5)) -> np.ndarray:
    """World points (K, 3) of the pixels of ``mask`` in a metric ``depth`` image.

    With ``noise`` (a :class:`~rpo_framework.task_settings.NoiseSettings` whose ``enabled`` is
    true) each depth gets axial Gaussian noise of sigma ``axial_base + axial_quadratic *
    z**2``, each pixel position a lateral Gaussian jitter of ``lateral_px`` pixels, and the
    noisy depth is quantised to multiples of ``quantization`` metres; all draws come from
    ``rng``. ``stride`` keeps every ``stride``-th row and column (for large flat surfaces).
    ``pixel_offset`` is where the renderer samples inside a pixel (see the module notes).
    """
    mask = np.asarray(mask, bool)
    if stride > 1:
        sub = np.zeros_like(mask)
        sub[::stride, ::stride] = True
        mask = mask & sub
    v, u = np.nonzero(mask)
    z = np.asarray(depth, np.float64)[v, u]
    uu = u.astype(np.float64) + pixel_offset[0]
    vv = v.astype(np.float64) + pixel_offset[1]
    if _noise_enabled(noise) and len(z):
        if rng is None:
            raise ValueError("depth noise needs a numpy Generator")
        sigma = noise.axial_base + noise.axial_quadratic * z * z
        z = z + rng.normal(0.0, 1.0, len(z)) * sigma
        if noise.lateral_px > 0:
            uu = uu + rng.normal(0.0, noise.lateral_px, len(z))
            vv = vv + rng.normal(0.0, noise.lateral_px, len(z))
        if noise.quantization > 0:
            z = np.round(z / noise.quantization) * noise.quantization
    return camera.backproject(uu, vv, z)


# ------------------------------------------------------------------------------- fusion


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Centroid of the points in each occupied cell of a world-aligned grid of ``voxel`` metres.

    Deterministic (cells come out in lexicographic order of their indices).
    """
    P = np.asarray(points, float).reshape(-1, 3)
    if len(P) == 0 or voxel <= 0:
        return P.copy()
    keys = np.floor(P / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    dims = keys.max(axis=0) + 1
    lin = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    _, inv, counts = np.unique(lin, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    sums = np.stack([np.bincount(inv, weights=P[:, k], minlength=len(counts)) for k in range(3)], axis=1)
    return sums / counts[:, None]


@dataclass
class CameraFrame:
    """One rendered camera: metric depth (H, W), an integer label image (H, W) and where
    the renderer samples inside a pixel."""

    camera: CameraModel
    depth: np.ndarray
    labels: np.ndarray
    pixel_offset: tuple[float, float] = (0.5, 0.5)
    info: dict[str, Any] = field(default_factory=dict)


def segment_points(frames: Sequence[CameraFrame], label_values: Sequence[int], noise: Any = None,
                   rng: np.random.Generator | None = None, stride: int = 1) -> tuple[np.ndarray, list[int]]:
    """Points of every frame whose label is in ``label_values``, concatenated over cameras.

    Returns the points (K, 3) and the number of pixels each camera contributed. Pixels at
    or beyond a camera's far plane (no geometry) are dropped.
    """
    values = np.asarray(sorted(set(int(x) for x in label_values)), np.int64)
    chunks, counts = [], []
    for fr in frames:
        if len(values) == 0:
            counts.append(0)
            continue
        mask = np.isin(fr.labels, values) & (fr.depth < fr.camera.zfar * 0.999)
        pts = depth_to_points(fr.camera, fr.depth, mask, noise, rng, stride, fr.pixel_offset)
        chunks.append(pts)
        counts.append(int(mask.sum()))
    P = np.concatenate(chunks) if chunks else np.zeros((0, 3))
    return P, counts


def make_observation(frames: Sequence[CameraFrame], object_labels: Sequence[int],
                     surface_labels: Mapping[str, Sequence[int]], n_points: int,
                     rng: np.random.Generator, noise: Any = None, object_voxel: float = OBJECT_VOXEL,
                     surface_voxel: float = SURFACE_VOXEL) -> Observation:
    """Fuse the cameras into the segmented object cloud and one cloud per surface.

    Args:
        frames: the rendered cameras.
        object_labels: label values of the object's pixels.
        surface_labels: surface name -> label values of that surface's pixels.
        n_points: size of the uniformly downsampled object cloud (the planner's ``X``).
        rng: draws the depth noise and the downsampling.
        noise: ``NoiseSettings`` (ignored unless ``enabled``).
        object_voxel, surface_voxel: voxel sizes of the fused dense clouds.

    Returns:
        ``Observation`` with ``object_points`` (voxel-downsampled dense cloud),
        ``object_points_ds`` (``n_points`` drawn uniformly from it; empty when the object
        is not seen), ``surface_points`` by name, and ``info`` holding the object's pixel
        count per camera (``object_pixels``) and the camera names.
    """
    obj_raw, obj_px = segment_points(frames, object_labels, noise, rng)
    obj = voxel_downsample(obj_raw, object_voxel)
    surfaces = {}
    # Surfaces are large and flat: every other pixel row/column at 640 x 480 is plenty for
    # a 1 cm grid.
    stride = max(1, int(round(max(fr.camera.width for fr in frames) / 320))) if frames else 1
    for name, labels in surface_labels.items():
        raw, _ = segment_points(frames, labels, noise, rng, stride=stride)
        surfaces[name] = voxel_downsample(raw, surface_voxel)
    ds = downsample_uniform(obj, n_points, rng) if len(obj) else np.zeros((0, 3))
    info = {
        "cameras": [fr.camera.name for fr in frames],
        "object_pixels": dict(zip((fr.camera.name for fr in frames), obj_px)),
        "n_object_raw": int(len(obj_raw)),
    }
    if not len(obj):
        info["warning"] = "the object is not visible from any camera"
    return Observation(object_points=obj, object_points_ds=ds, surface_points=surfaces, info=info)
