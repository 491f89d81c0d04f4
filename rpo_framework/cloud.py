"""Planning for an object known only from the user's own point cloud (``--cloud FILE``).

``rpo plan TASK --cloud object.ply`` (``rpo.plan(task, cloud=...)``) plans the task's
skeleton for the object seen in a segmented cloud instead of the one the simulator builds
from the task's shape; ``rpo run`` with the same option (``rpo.execute``) then executes the
plan in the simulator, with the task's true object (:meth:`CloudSession.execution_session`).

What comes from where:

* **The cloud** (:func:`read_cloud`): a ``.ply`` or ``.pcd`` file (read with Open3D) or a
  ``.npy`` array of shape (N, 3) (read with numpy), in metres, in the robot's world frame,
  or in a frame that ``--cloud-frame`` maps to the world (:func:`parse_frame`).
* **The planner's observation** is that cloud, downsampled as the perception downsamples
  a fused camera cloud: centroids of a 3 mm grid
  (:data:`~rpo_framework.perception.OBJECT_VOXEL`) for the dense cloud, then
  ``perception.n_points`` of them drawn uniformly (:func:`cloud_observation`). The surface
  clouds come from the task's surfaces, seen by the simulated cameras in the planning scene.
* **The collision geometry** of the object, for every feasibility check, is the convex
  hull (trimesh) of the cloud together with the cloud's projection onto the top face of
  its support surface: the cameras never see the face the object rests on, so the hull is
  closed down to the surface the object stands on. Noise only makes the hull larger.
  The planning scene is the task's scene with this hull as the object
  (:func:`planning_task`), resting on the support surface.
* **The support surface** is the task surface under the cloud's centre whose top face is
  nearest to the cloud's lowest points (:func:`support_surface`).
* **The object's frame**: its orientation is the task's start orientation (``object.start``:
  which face is down and the yaw), its origin the centre of the hull's bounding box in
  those axes (the origin of the primitive shapes); its position therefore comes from the
  cloud, not from the task.
* **The goal** is the task's goal for that frame: a relative goal is applied to the cloud's
  pose, a stable goal rests the hull on its surface, and the equivalents under the task
  shape's symmetries are kept (:func:`cloud_goal_poses`).

A cloud that cannot be planned for is one :class:`~rpo_framework.errors.RpoError` (exit
status 2): a missing, unreadable or empty file, points that are NaN or infinite, fewer
than :data:`MIN_CLOUD_POINTS` distinct points on the 3 mm grid, an object larger than
:data:`~rpo_framework.scene.OBJECT_SIDE_RANGE` allows, or a cloud that does not stand on
any of the task's surfaces (:data:`SURFACE_BELOW_M`, :data:`SURFACE_ABOVE_M`).

:func:`save_observed_cloud` (``examples/save_cloud.py``) saves a simulated observation of a
task's object, a cloud of the expected format.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from .errors import RpoError
from .geometry import downsample_uniform, from_pose7, import_open3d, invert, make_transform, pose_error, to_pose7
from .geometry import transform_points
from .interfaces import CloudState, Observation
from .perception import OBJECT_VOXEL, voxel_downsample
from .session import RunReport, Session, execute_run, open_session, plan_run
from ._checks import _check_regular_file, _os_reason
from .scene import OBJECT_SIDE_RANGE, POSITION_LIMIT, MeshShape, shape_symmetries
from .task import ObjectSpec, PoseSpec, Task

#: File formats of ``--cloud`` (by suffix, any case).
CLOUD_SUFFIXES = (".ply", ".pcd", ".npy")
#: Cloud files larger than this are refused before reading.
MAX_CLOUD_BYTES = 1 << 30
#: Fewest distinct points (cells of the perception's 3 mm grid) a cloud must have: the
#: learned samplers take 100-point clouds, and a hull of fewer points says little.
MIN_CLOUD_POINTS = 100
#: The cloud's lowest points (1st percentile of the heights above a surface's top face)
#: may lie at most this far below the top (noise)...
SURFACE_BELOW_M = 0.01
#: ... and at most this far above it (the lowest part of an object is often unseen).
SURFACE_ABOVE_M = 0.03
#: A --cloud-frame matrix is rigid when R R^T and det R are this close to I and 1.
RIGID_TOL = 1e-4


# ------------------------------------------------------------------------------ reading


@contextlib.contextmanager
def _quiet_c_output() -> Iterator[None]:
    """Silence C-level output on stdout and stderr, buffered output included (Open3D's PLY
    reader prints "RPly: ..." there for a broken file; the error that follows is the one
    message)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, OSError, ValueError):
            stream.flush()
    fds = [1, 2]  # C code writes to the descriptors, whatever Python's streams are
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "wb") as null:
            for fd in fds:
                os.dup2(null.fileno(), fd)
        yield
    finally:
        with contextlib.suppress(OSError, AttributeError):  # C stdio buffers go to /dev/null too
            import ctypes

            ctypes.CDLL(None).fflush(None)
        for fd, s in zip(fds, saved):
            os.dup2(s, fd)
            os.close(s)


def read_cloud(path: str | Path) -> np.ndarray:
    """The points (N, 3) of a cloud file: ``.ply`` / ``.pcd`` (Open3D) or ``.npy`` (numpy,
    an array of shape (N, 3)). Every problem is one :class:`RpoError`: unknown format,
    missing or unreadable file, no points, points that are NaN or infinite."""
    path = Path(path).expanduser()
    what = f"cloud file {path}"
    suffix = path.suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise RpoError(f"{what}: unknown point-cloud format {path.suffix or '(no suffix)'!r}; "
                       f"expected one of {', '.join(CLOUD_SUFFIXES)}")
    _check_regular_file(path, MAX_CLOUD_BYTES, "cloud file", missing=f"cloud file not found: {path}")
    try:
        with open(path, "rb") as f:
            head = f.read(1)
    except OSError as exc:
        raise RpoError(f"{what}: cannot be read ({_os_reason(exc)})") from None
    if not head:
        raise RpoError(f"{what}: the file is empty (0 bytes)")
    if suffix == ".npy":
        P = _read_npy(path, what)
    else:
        o3d = import_open3d()
        try:
            with _quiet_c_output():
                pcd = o3d.io.read_point_cloud(str(path), format=suffix[1:], remove_nan_points=False,
                                              remove_infinite_points=False)
        except (RuntimeError, MemoryError, ValueError, OSError) as exc:  # e.g. a header that asks for 10^12 points
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise RpoError(f"{what}: Open3D cannot read it as a {suffix[1:].upper()} point cloud "
                           f"({reason[:200]})") from None
        P = np.asarray(pcd.points, dtype=float).reshape(-1, 3).copy()
        if len(P) == 0:
            raise RpoError(f"{what}: no points read (the file holds none, or it is not a {suffix[1:].upper()} "
                           f"point cloud Open3D can read)")
    if len(P) == 0:
        raise RpoError(f"{what}: the cloud holds no points")
    bad = ~np.isfinite(P).all(axis=1)
    if bad.any():
        raise RpoError(f"{what}: {int(bad.sum())} of {len(P)} points have NaN or infinite coordinates "
                       f"(remove them first, e.g. with Open3D's remove_non_finite_points)")
    return P


def _read_npy(path: Path, what: str) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError, MemoryError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RpoError(f"{what}: not a NumPy .npy array of numbers ({reason[:200]})") from None
    if not isinstance(arr, np.ndarray):  # an .npz archive named .npy
        with contextlib.suppress(Exception):
            arr.close()
        raise RpoError(f"{what}: not a NumPy .npy array (an .npz archive?); save the points with numpy.save")
    if arr.dtype.kind not in "fiu":
        raise RpoError(f"{what}: expected an array of numbers of shape (N, 3), got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        if arr.size == 0:
            raise RpoError(f"{what}: the cloud holds no points")
        raise RpoError(f"{what}: expected an array of shape (N, 3) (x, y, z in metres), got shape {arr.shape}")
    return arr.astype(float)


def save_cloud(path: str | Path, points: np.ndarray) -> Path:
    """Write points (N, 3) as ``.ply`` / ``.pcd`` (Open3D, binary) or ``.npy`` (numpy)."""
    path = Path(path)
    P = np.asarray(points, float).reshape(-1, 3)
    suffix = path.suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise RpoError(f"{path}: unknown point-cloud format {path.suffix or '(no suffix)'!r}; "
                       f"expected one of {', '.join(CLOUD_SUFFIXES)}")
    if not len(P):
        raise RpoError(f"{path}: no points to save")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".npy":
        np.save(path, P)
        return path
    o3d = import_open3d()
    if not o3d.io.write_point_cloud(str(path), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))):
        raise RpoError(f"{path}: Open3D could not write the cloud")
    return path


# ------------------------------------------------------------------------------- frames


def parse_frame(spec: str | Path | Sequence[float] | np.ndarray) -> np.ndarray:
    """The 4x4 transform from a cloud's frame to the world (``--cloud-frame``).

    ``spec`` is 16 numbers (a 4x4 matrix, row by row), 7 numbers ``x y z qx qy qz qw``
    (position in metres, then a quaternion with the scalar last, as in rpo's 7-vectors and
    ROS messages; normalised on use), separated by commas or spaces, or the path of a
    ``.npy`` or ``.txt`` file holding either. A matrix must be rigid (a rotation and a
    translation, last row 0 0 0 1)."""
    where = "--cloud-frame"
    if isinstance(spec, (str, Path)):
        text = str(spec).strip()
        path = Path(text).expanduser()
        if path.suffix.lower() in (".npy", ".txt") or path.is_file():
            values = _read_frame_file(path, where)
        else:
            try:
                values = _numbers(text)
            except ValueError:
                raise RpoError(f"{where}: expected 16 numbers (a 4x4 matrix, row by row), 7 numbers "
                               f"(x y z qx qy qz qw) or a .npy/.txt file of them, got {text[:80]!r}") from None
    else:
        try:
            values = np.asarray(spec, float)
        except (TypeError, ValueError):
            raise RpoError(f"{where}: expected 16 or 7 numbers") from None
    values = np.asarray(values, float)
    if not np.all(np.isfinite(values)):
        raise RpoError(f"{where}: every number must be finite")
    if values.size == 16:
        T = values.reshape(4, 4).copy()
        if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
            raise RpoError(f"{where}: the matrix's last row must be 0 0 0 1, got {np.round(T[3], 6).tolist()}")
        R = T[:3, :3]
        if not (np.allclose(R @ R.T, np.eye(3), atol=RIGID_TOL) and abs(np.linalg.det(R) - 1.0) < RIGID_TOL):
            raise RpoError(f"{where}: the matrix is not rigid (its 3x3 part must be a rotation: orthonormal, "
                           f"determinant +1; no scaling, shear or mirroring)")
        return T
    if values.size == 7:
        if not np.linalg.norm(values[3:]) > 1e-9:
            raise RpoError(f"{where}: the quaternion (qx, qy, qz, qw) is zero")
        return from_pose7(values.ravel())
    raise RpoError(f"{where}: expected 16 numbers (a 4x4 matrix, row by row) or 7 (x y z qx qy qz qw), "
                   f"got {values.size}")


def _numbers(text: str) -> np.ndarray:
    """The numbers in ``text``, separated by commas or white space (``#`` starts a comment)."""
    text = "\n".join(line.split("#", 1)[0] for line in text.splitlines())
    return np.array([float(p) for p in re.split(r"[,\s]+", text.strip().strip("[]()")) if p], float)


def _read_frame_file(path: Path, where: str) -> np.ndarray:
    _check_regular_file(path, 1 << 20, f"{where} file", missing=f"{where}: file not found: {path}")
    try:
        if path.suffix.lower() == ".npy":
            values = np.load(path, allow_pickle=False)
            if not isinstance(values, np.ndarray) or values.dtype.kind not in "fiu":
                raise ValueError("not an array of numbers")
            return np.asarray(values, float)
        return _numbers(path.read_text("utf-8"))
    except (ValueError, OSError, UnicodeDecodeError, EOFError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RpoError(f"{where}: cannot read {path} as numbers ({reason[:200]})") from None


# ------------------------------------------------------------------------------ the object


@dataclass
class CloudObject:
    """The object as the cloud shows it, ready to plan for.

    Attributes:
        source: where the points came from (the file name).
        points: the cloud in the world frame, as given (after ``--cloud-frame``).
        dense: ``points`` on the perception's 3 mm grid (the planner's dense cloud).
        surface: name of the task surface it rests on.
        pose: world pose of its body frame (the task's start orientation, the origin at
            the centre of the hull's bounding box).
        hull: the collision geometry, a ``trimesh.Trimesh`` in the body frame (convex hull
            of the cloud and its projection onto the support surface's top face).
        frame: the ``--cloud-frame`` transform (``None``: the cloud was in the world frame).
    """

    source: str
    points: np.ndarray
    dense: np.ndarray
    surface: str
    pose: np.ndarray
    hull: Any
    frame: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """What ``plan.json`` and ``stats.json`` record under ``cloud``."""
        ext = np.asarray(self.hull.extents, float)
        return {
            "file": self.source,
            "frame": None if self.frame is None else np.round(self.frame, 9).tolist(),
            "points": int(len(self.points)),
            "points_on_grid": int(len(self.dense)),
            "surface": self.surface,
            "pose": [round(float(x), 6) for x in to_pose7(self.pose)],
            "collision": "convex hull of the cloud and its projection onto the support surface",
            "hull_vertices": int(len(self.hull.vertices)),
            "hull_extents": [round(float(x), 5) for x in ext],
            "hull_volume_cm3": round(float(self.hull.volume) * 1e6, 3),
            **self.info,
        }


def load_cloud_object(task: Task, path: str | Path, frame: Any = None) -> CloudObject:
    """Read and check a ``--cloud`` file (and ``--cloud-frame``) for ``task``; one
    :class:`RpoError` for anything that cannot be planned for."""
    T = None if frame is None else parse_frame(frame)
    P = read_cloud(path)
    if T is not None:
        P = transform_points(T, P)
    return cloud_object(task, P, source=str(path), frame=T)


def cloud_object(task: Task, points: np.ndarray, source: str | None = None,
                 frame: np.ndarray | None = None) -> CloudObject:
    """The :class:`CloudObject` of world-frame ``points`` (N, 3) for ``task`` (``source``
    names them in messages: the file)."""
    import trimesh

    P = np.asarray(points, float).reshape(-1, 3)
    what = "cloud" if source is None else f"cloud {source}"
    if not len(P):
        raise RpoError(f"{what}: the cloud holds no points")
    if not np.all(np.isfinite(P)):
        raise RpoError(f"{what}: points with NaN or infinite coordinates")
    far = float(np.abs(P).max())
    if far > POSITION_LIMIT:
        raise RpoError(f"{what}: far off the task's surfaces: it has points {far:.3g} m from the robot's origin "
                       f"(positions are within {POSITION_LIMIT:g} m; is it in metres, in the robot's world frame? "
                       f"see --cloud-frame)")
    dense = voxel_downsample(P, OBJECT_VOXEL)
    if len(dense) < MIN_CLOUD_POINTS:
        raise RpoError(f"{what}: too few points: {len(dense)} distinct points on the {OBJECT_VOXEL * 1000:g} mm grid "
                       f"({len(P)} in the cloud); at least {MIN_CLOUD_POINTS} are needed")
    lo, hi = OBJECT_SIDE_RANGE
    span = dense.max(axis=0) - dense.min(axis=0)
    if span.max() > hi:
        raise RpoError(f"{what}: the cloud spans {np.round(span, 3).tolist()} m; an object's sides are at most "
                       f"{hi:g} m (is it in metres, and segmented: the object's points only?)")
    surf = support_surface(task, dense, what)
    # Close the hull down to the support surface: the resting face is never seen.
    top = surf.top_frame()
    local = transform_points(invert(top), dense)
    local[:, 2] = np.maximum(local[:, 2], 0.0)
    base = local.copy()
    base[:, 2] = 0.0
    try:
        hull = trimesh.convex.convex_hull(transform_points(top, np.vstack([local, base])))
        ok = len(hull.faces) > 0 and float(hull.volume) > 0
    except Exception:  # qhull fails on flat or degenerate point sets
        ok = False
    if not ok:
        raise RpoError(f"{what}: the cloud encloses no volume above the surface {surf.name!r} "
                       f"(its convex hull is flat)")
    R = task.start_pose()[:3, :3]
    body = np.asarray(hull.vertices) @ R  # the hull's vertices in the start orientation's axes
    center = R @ ((body.min(axis=0) + body.max(axis=0)) / 2)
    pose = make_transform(R, center)
    hull.apply_transform(invert(pose))
    ext = np.asarray(hull.extents, float)
    if ext.min() < lo or ext.max() > hi:
        raise RpoError(f"{what}: the object it shows is {np.round(ext, 4).tolist()} m in the task's start orientation; "
                       f"each side must be within [{lo:g}, {hi:g}] m")
    return CloudObject(source=source or "(points)", points=P, dense=dense, surface=surf.name, pose=pose, hull=hull,
                       frame=frame)


def support_surface(task: Task, dense: np.ndarray, what: str = "cloud") -> Any:
    """The task surface the cloud stands on: its centre over the surface's top face and
    its lowest points (1st percentile of heights) between :data:`SURFACE_BELOW_M` below
    and :data:`SURFACE_ABOVE_M` above the top; the nearest such surface. One
    :class:`RpoError` describing where the cloud is when none fits."""
    centre = dense.mean(axis=0)
    fits, under = [], []
    for s in task.surfaces:
        heights = transform_points(invert(s.top_frame()), dense)[:, 2]
        bottom = float(np.percentile(heights, 1))
        if not s.contains_xy(centre[:2]):
            continue
        under.append((s, bottom))
        if -SURFACE_BELOW_M <= bottom <= SURFACE_ABOVE_M:
            fits.append((abs(bottom), s))
    if fits:
        return min(fits, key=lambda f: f[0])[1]
    at = np.round(centre, 3).tolist()
    hint = " (is it in the robot's world frame, in metres? see --cloud-frame)"
    if not under:
        names = ", ".join(s.name for s in task.surfaces)
        raise RpoError(f"{what}: far off the task's surfaces: its centre {at} is over none of them ({names}){hint}")
    s, bottom = min(under, key=lambda u: abs(u[1]))
    side = f"{bottom * 100:.1f} cm above" if bottom > 0 else f"{-bottom * 100:.1f} cm below"
    raise RpoError(f"{what}: far off the task's surfaces: its lowest points are {side} the top of {s.name!r} "
                   f"(at most {SURFACE_ABOVE_M * 100:g} cm above or {SURFACE_BELOW_M * 100:g} cm below){hint}")


# ---------------------------------------------------------------------- planning scene


def planning_task(task: Task, obj: CloudObject, hull_file: str | Path) -> Task:
    """``task`` with the cloud's hull (written to ``hull_file``) as its object, starting at
    the cloud's pose: the scene the planner checks feasibility in. The mesh is loaded here
    (``hull_file`` may be removed afterwards)."""
    obj.hull.export(str(hull_file))
    start = to_pose7(obj.pose)
    spec = ObjectSpec(shape=MeshShape(type="mesh", file=str(hull_file), collision="convex"),
                      start=PoseSpec(position=start[:3].tolist(), quat=start[3:].tolist()),
                      mass=task.object.mass, friction=task.object.friction, color=list(task.object.color))
    derived = task.model_copy(deep=True, update={"object": spec})
    derived.object.mesh  # noqa: B018 -- read and checked now, while the file exists
    return derived


def cloud_goal_poses(task: Task, obj: CloudObject, derived: Task) -> list[np.ndarray]:
    """The task's goal for the cloud's object (nominal first, then its equivalents under
    the symmetries of the task's shape); RpoError when it is off every surface."""
    goal = derived.goal_pose(obj.pose)  # relative: applied to the cloud's pose; stable: the hull rests
    if not any(s.contains_xy(goal[:2, 3]) for s in task.surfaces):
        raise RpoError(f"goal: the goal position {np.round(goal[:3, 3], 3).tolist()} for the cloud's object is "
                       f"off every surface")
    return [goal @ S for S in shape_symmetries(task.object.shape)]


def cloud_observation(obj: CloudObject, surface_points: dict[str, np.ndarray], n_points: int,
                      rng: np.random.Generator) -> Observation:
    """The planner's observation: the user's cloud on the perception's 3 mm grid, its
    ``n_points`` uniform subset, and the given surface clouds."""
    ds = downsample_uniform(obj.dense, n_points, rng)
    return Observation(object_points=obj.dense.copy(), object_points_ds=ds, surface_points=dict(surface_points),
                       info={"source": obj.source, "n_object_raw": int(len(obj.points))})


class CloudSession(Session):
    """A session on the planning scene (the cloud's hull as the object) whose planner
    observes the user's cloud and aims at the cloud's goal (:func:`open_cloud_session`).
    It plans only; :meth:`execution_session` gives the scene to execute the plan in."""

    cloud: CloudObject
    goals: list[np.ndarray]
    source_task: Task  # the task as given (its object built from its shape)

    def goal_poses(self) -> list[np.ndarray]:
        return self.goals

    def observe_root(self, surface: str | None = None, root_id: int = 0) -> tuple[Observation, CloudState]:
        seen = self.backend.observe()  # the task's surfaces as the cameras see them
        obs = cloud_observation(self.cloud, seen.surface_points, self.task.perception.n_points,
                                np.random.default_rng([self.seed, 0]))
        root = CloudState.from_observation(obs, root_id=root_id, surface=surface or self.cloud.surface)
        return obs, root

    def execute(self, plan: Any, on_step: Any = None, progress: Any = None) -> list:
        raise RuntimeError("a cloud session only plans (its object is the cloud's hull); execute the plan in "
                           "execution_session(), as rpo.execute and run_cloud_task do")

    def execution_session(self, report: RunReport | None = None) -> Session:
        """Close this planning scene and open the task's own (the true object, built from
        the task's shape at its start) to execute the plan in, aiming at the same goal.
        With ``report`` (from ``plan_run`` here), its ``before`` picture becomes the true
        scene's and its ``cloud`` entry gets ``pose_vs_true_object``: how far the cloud's
        object frame is from the true object's (cm / deg, up to the shape's symmetries)."""
        T_des, T_des_equivalent = self.T_des, self.T_des_equivalent
        self.close()
        session = open_session(self.source_task, self.registry, self.seed)
        session.T_des, session.T_des_equivalent = T_des, T_des_equivalent
        if report is not None:
            try:
                report.images["before"] = session.backend.render()
                true_start = session.backend.object_pose()
                cm, deg = min((pose_error(self.cloud.pose, true_start @ S)
                               for S in shape_symmetries(self.source_task.object.shape)), key=lambda e: (e[1], e[0]))
                report.cloud = {**(report.cloud or self.cloud.summary()),
                                "pose_vs_true_object": {"cm": round(cm, 3), "deg": round(deg, 3)}}
            except BaseException:
                session.close()
                raise
        return session

    def close(self) -> None:
        if not getattr(self, "_closed", False):
            self._closed = True
            super().close()


def open_cloud_session(task: Task, obj: CloudObject, registry: Any = None, seed: int | None = None) -> CloudSession:
    """The planning session of ``task`` for the cloud's object (see the module notes)."""
    with tempfile.TemporaryDirectory(prefix="rpo_cloud_") as tmp:
        derived = planning_task(task, obj, Path(tmp) / "cloud_hull.obj")
    goals = cloud_goal_poses(task, obj, derived)
    base = open_session(derived, registry, seed)
    # build_scene let the hull settle; the plan is made for the pose the cloud shows
    base.backend.set_object_pose(obj.pose)
    session = CloudSession(base.task, base.registry, base.backend, base.steps, base.seed)
    session.cloud, session.goals, session.source_task = obj, goals, task
    return session


def as_cloud_object(task: Task, cloud: Any, frame: Any = None) -> CloudObject:
    """What the Python API's ``cloud`` argument may be, as a :class:`CloudObject`: the
    path of a ``.ply`` / ``.pcd`` / ``.npy`` file, an (N, 3) array of points or a
    :class:`CloudObject`; ``frame`` as ``--cloud-frame`` (from the cloud's frame to the
    world). One :class:`RpoError` for anything that cannot be planned for."""
    if isinstance(cloud, CloudObject):
        if frame is not None:
            raise RpoError("cloud_frame applies to a cloud file or an array of points, not to a CloudObject")
        return cloud
    if isinstance(cloud, (str, os.PathLike)):
        return load_cloud_object(task, cloud, frame)
    try:
        P = np.asarray(cloud, dtype=float)
    except (TypeError, ValueError):
        raise RpoError(f"cloud: expected the path of a point-cloud file, an (N, 3) array of points or a CloudObject, "
                       f"got {type(cloud).__name__}") from None
    if P.ndim != 2 or P.shape[1] != 3:
        raise RpoError(f"cloud: expected an array of shape (N, 3) (x, y, z in metres), got shape {P.shape}")
    bad = ~np.isfinite(P).all(axis=1)
    if bad.any():
        raise RpoError(f"cloud: {int(bad.sum())} of {len(P)} points have NaN or infinite coordinates")
    T = None if frame is None else parse_frame(frame)
    return cloud_object(task, P if T is None else transform_points(T, P), source="(array)", frame=T)


def run_cloud_task(task: Task, registry: Any = None, seed: int | None = None, execute: bool = True,
                   progress: Callable[[dict], None] | None = None, on_step: Callable[[Any], None] | None = None, *,
                   cloud: Any, cloud_frame: Any = None) -> RunReport:
    """:func:`~rpo_framework.session.run_task` for the object of a cloud (the same
    arguments; ``cloud`` and ``cloud_frame`` as for :func:`as_cloud_object`): plan in the
    planning scene (the cloud's hull as the object, the user's cloud as the observation);
    with ``execute``, run the plan in the task's own scene (the true object, as the
    simulator builds it) and measure the final pose against the task's goal there. The
    report's ``start_pose`` and ``goal_pose`` are the cloud's; its ``cloud`` entry says
    what the plan was made from. ``rpo.run(task, cloud=...)`` does the same."""
    obj = as_cloud_object(task, cloud, cloud_frame)
    session = open_cloud_session(task, obj, registry, seed)
    try:
        report = plan_run(session, progress)
        report.cloud = obj.summary()
        if not (execute and report.plan.found):
            return report
        session = session.execution_session(report)
        return execute_run(session, report, on_step, progress)
    finally:
        session.close()


# ------------------------------------------------------------------ clouds to plan from


def observe_object_cloud(task: Task, registry: Any = None, seed: int | None = None) -> np.ndarray:
    """A simulated observation of the task's object at its start: the fused, segmented
    camera cloud on the 3 mm grid (world frame), with the task's perception settings
    (``perception.noise`` included)."""
    from .registry import get_registry

    registry = registry or get_registry()
    backend = registry.create("backend", task.backend, **task.backend_settings)
    try:
        backend.build_scene(task)
        backend.reset(task.planner.seed if seed is None else seed)
        return np.asarray(backend.observe().object_points, float).copy()
    finally:
        backend.close()


def save_observed_cloud(task: Task, path: str | Path, registry: Any = None, seed: int | None = None,
                        drop: float = 0.0, frame: Any = None) -> dict[str, Any]:
    """Save :func:`observe_object_cloud` to ``path`` (``.ply``, ``.pcd`` or ``.npy``),
    with a fraction ``drop`` of its points removed at random (seeded) and, given
    ``frame`` (a ``--cloud-frame`` transform from the file's frame to the world), in that
    frame, so that ``--cloud PATH --cloud-frame FRAME`` gives the world cloud back."""
    if not 0.0 <= drop < 1.0:
        raise RpoError(f"drop must be within [0, 1), got {drop}")
    seed = task.planner.seed if seed is None else seed
    P = observe_object_cloud(task, registry, seed)
    if not len(P):
        raise RpoError(f"{task.name}: the cameras do not see the object")
    n = len(P)
    if drop > 0:
        keep = np.random.default_rng([seed, 7]).permutation(n)[: int(round(n * (1.0 - drop)))]
        P = P[np.sort(keep)]
    if frame is not None:
        P = transform_points(invert(parse_frame(frame)), P)
    save_cloud(path, P)
    return {"file": str(path), "points": int(len(P)), "observed": n, "dropped": n - len(P),
            "noise": bool(task.perception.noise.enabled), "seed": int(seed)}
