"""The scene vocabulary: support surfaces, object shapes, the robot's table and the shapes'
symmetries.

What a scene is made of, apart from how a task file spells it: :class:`Surface` (a box or
the robot's own table), the shapes :class:`Cuboid`, :class:`Cylinder`, :class:`Bottle` and
:class:`MeshShape` (the union :data:`Shape`), the table's geometry (:data:`TABLE_TOP_Z`,
:data:`TABLE_CENTER_XY`, :data:`TABLE_SIZE`), a shape's mesh (:func:`object_mesh`) and its
symmetries (:func:`shape_symmetries`), and the bounds on sizes, positions and angles that
every one of them obeys.

The classes are pydantic models: the task schema (:mod:`rpo_framework.task`) composes them,
so a task file's surfaces and shapes are validated, bounds and messages included, by the
classes defined here. Backends, samplers and preconditions read them as plain values and
import them from this module, never from the schema.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Iterable, Literal, Union

import numpy as np
from pydantic import Field, field_validator, model_validator

from ._checks import _Model, _check_regular_file, _os_reason, _positive_vector, _short, _vector
from .errors import RpoError
from .geometry import invert, make_transform, rpy_to_matrix

#: World geometry of the YuMi's table (robot description: top at z = 0.1).
TABLE_TOP_Z = 0.1
TABLE_CENTER_XY = (0.11091, 0.0)
TABLE_SIZE = (0.979, 1.0, 0.0191)  # x, y (world frame) and thickness


# ------------------------------------------------------------------------------- bounds
#
# What a scene may hold (docs/tasks.md, "Bounds"): sizes a YuMi's palms can handle,
# positions within a few metres of the robot, angles within two turns.

#: Side lengths of an object (cuboid sides, cylinder and bottle heights and diameters, a
#: mesh's bounding box after scaling), metres.
OBJECT_SIDE_RANGE = (0.005, 0.6)
#: Side lengths (x, y, thickness) of a box surface, metres.
SURFACE_SIDE_RANGE = (0.005, 2.0)
#: Every coordinate of a position (surface tops, poses, relative goals), metres.
POSITION_LIMIT = 5.0
#: Every angle (yaw_deg, rpy_deg), degrees.
ANGLE_LIMIT_DEG = 720.0
#: Mesh files larger than this are refused before they are read.
MAX_MESH_BYTES = 100 << 20

_Degrees = Annotated[float, Field(ge=-ANGLE_LIMIT_DEG, le=ANGLE_LIMIT_DEG)]
_POS = dict(limit=POSITION_LIMIT, what="each coordinate", unit="m")
_ANG = dict(limit=ANGLE_LIMIT_DEG, what="each angle", unit="degrees")


# ----------------------------------------------------------------------------- surfaces


class Surface(_Model):
    """A flat support surface, a box whose top face the object can rest on.

    ``kind: table`` is the robot's own table (its geometry comes from the robot
    description; ``size``/``top`` may be omitted). Any other surface is a box of ``size``
    (x, y, thickness in metres) whose top-face centre is at ``top`` (world frame), rotated
    by ``yaw_deg`` about z, standing on ``legs`` down to the table when ``legs`` is true.
    """

    name: str
    kind: Literal["table", "box"] = "box"
    size: list[float] | None = None
    top: list[float] | None = None
    yaw_deg: _Degrees = 0.0
    friction: float = Field(0.2, ge=0.0, le=5.0)
    legs: bool = True

    _size = field_validator("size", mode="before")(
        lambda cls, v: None if v is None else _positive_vector(3, SURFACE_SIDE_RANGE)(v))
    _top = field_validator("top", mode="before")(lambda cls, v: None if v is None else _vector(3, **_POS)(v))

    @model_validator(mode="after")
    def _fill(self) -> "Surface":
        if self.kind == "table":
            if self.size is None:
                self.size = list(TABLE_SIZE)
            if self.top is None:
                self.top = [TABLE_CENTER_XY[0], TABLE_CENTER_XY[1], TABLE_TOP_Z]
        else:
            missing = [k for k in ("size", "top") if getattr(self, k) is None]
            if missing:
                raise ValueError(f"a box surface needs {' and '.join(missing)}")
        return self

    @property
    def top_z(self) -> float:
        return float(self.top[2])

    def top_frame(self) -> np.ndarray:
        """World pose of the top-face centre (z up)."""
        return make_transform(rpy_to_matrix([0, 0, np.radians(self.yaw_deg)]), self.top)

    def contains_xy(self, xy: Iterable[float], margin: float = 0.0) -> bool:
        """Whether a planar point lies within the top face, shrunk by ``margin``."""
        local = invert(self.top_frame()) @ np.array([*list(xy)[:2], self.top_z, 1.0])
        hx, hy = self.size[0] / 2 - margin, self.size[1] / 2 - margin
        return bool(abs(local[0]) <= hx and abs(local[1]) <= hy)


# ------------------------------------------------------------------------------ objects


_SIDE = dict(ge=OBJECT_SIDE_RANGE[0], le=OBJECT_SIDE_RANGE[1])
_RADIUS = dict(ge=OBJECT_SIDE_RANGE[0] / 2, le=OBJECT_SIDE_RANGE[1] / 2)


class Cuboid(_Model):
    type: Literal["cuboid"]
    size: list[float]
    _size = field_validator("size", mode="before")(lambda cls, v: _positive_vector(3, OBJECT_SIDE_RANGE)(v))


class Cylinder(_Model):
    type: Literal["cylinder"]
    radius: float = Field(**_RADIUS)
    height: float = Field(**_SIDE)


class Bottle(_Model):
    """A procedurally made bottle: a cylinder body, a shoulder and a neck (revolved profile)."""

    type: Literal["bottle"]
    radius: float = Field(0.035, **_RADIUS)
    height: float = Field(0.16, **_SIDE)
    neck_radius: float = Field(0.012, gt=0, le=_RADIUS["le"])
    neck_height: float = Field(0.04, gt=0, le=_SIDE["le"])

    @model_validator(mode="after")
    def _proportions(self) -> "Bottle":
        if self.neck_radius > self.radius:
            raise ValueError(f"neck_radius {self.neck_radius:g} is larger than radius {self.radius:g}")
        if self.neck_height >= self.height:
            raise ValueError(f"neck_height {self.neck_height:g} is not less than height {self.height:g}")
        return self


class MeshShape(_Model):
    """A mesh file (anything trimesh reads), scaled; collision from its convex hull
    (``collision: convex``) or a convex decomposition (``collision: decomposed``)."""

    type: Literal["mesh"]
    file: str
    scale: float | list[float] = 1.0
    collision: Literal["convex", "decomposed"] = "convex"

    @field_validator("file")
    @classmethod
    def _file(cls, v: str) -> str:
        if not v.strip() or "\x00" in v:
            raise ValueError("expected the path of a mesh file")
        return v

    @field_validator("scale", mode="before")
    @classmethod
    def _scale(cls, v: Any) -> Any:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            try:
                v = float(v)
            except OverflowError:
                v = float("inf")
            if not (np.isfinite(v) and v > 0):
                raise ValueError("expected a positive number or 3 positive numbers")
            return v
        try:
            return _positive_vector(3)(v)
        except ValueError:
            raise ValueError("expected a positive number or 3 positive numbers") from None


Shape = Annotated[Union[Cuboid, Cylinder, Bottle, MeshShape], Field(discriminator="type")]


def object_mesh(shape: Any):
    import trimesh

    if isinstance(shape, Cuboid):
        return trimesh.creation.box(extents=shape.size)
    if isinstance(shape, Cylinder):
        return trimesh.creation.cylinder(radius=shape.radius, height=shape.height, sections=32)
    if isinstance(shape, Bottle):
        body = shape.height - shape.neck_height
        shoulder = min(0.25 * body, 2.0 * (shape.radius - shape.neck_radius))
        r, rn = shape.radius, shape.neck_radius
        profile = np.array([
            [0.0, 0.0], [r, 0.0], [r, body - shoulder], [rn, body], [rn, shape.height], [0.0, shape.height],
        ])
        mesh = trimesh.creation.revolve(profile, sections=32)
        mesh.apply_translation([0, 0, -shape.height / 2])
        return mesh
    if isinstance(shape, MeshShape):
        return _load_mesh(shape)
    raise TypeError(f"unknown shape {shape!r}")


def _load_mesh(shape: "MeshShape"):
    """The mesh file of ``shape``, scaled, checked to be a mesh of sensible size."""
    import trimesh

    where = "object.shape.file"
    path = Path(shape.file).expanduser()
    _check_regular_file(path, MAX_MESH_BYTES, f"{where}: mesh file", missing=f"{where}: mesh file not found: {shape.file}")
    try:
        with open(path, "rb") as f:
            f.read(1)
    except OSError as exc:
        raise RpoError(f"{where}: cannot read mesh {shape.file}: {_os_reason(exc)}") from None
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh raises many types for bad files
        raise RpoError(f"{where}: cannot read mesh {shape.file}: {_short(str(exc) or type(exc).__name__, 200)}") from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise RpoError(f"{where}: {shape.file} is not a triangle mesh (trimesh read a {type(mesh).__name__})")
    if len(mesh.faces) == 0:
        raise RpoError(f"{where}: {shape.file} is not a mesh: no faces (an empty file or one trimesh cannot parse "
                       f"as {path.suffix or 'a mesh'})")
    if not np.all(np.isfinite(mesh.vertices)):
        raise RpoError(f"{where}: {shape.file} has vertices that are not finite numbers")
    scale = shape.scale if isinstance(shape.scale, list) else [shape.scale] * 3
    mesh.apply_scale(scale) if len(set(scale)) == 1 else mesh.apply_transform(np.diag([*scale, 1.0]))
    extents = np.asarray(mesh.extents, float)
    lo, hi = OBJECT_SIDE_RANGE
    if not (np.all(np.isfinite(extents)) and np.all(extents >= lo) and np.all(extents <= hi)):
        raise RpoError(f"{where}: {shape.file} scaled by {shape.scale} is {np.round(extents, 4).tolist()} m; "
                       f"each side of an object must be within [{lo:g}, {hi:g}] m (set object.shape.scale)")
    try:
        hull = mesh.convex_hull
        ok = len(hull.faces) > 0 and float(hull.volume) > 0
    except Exception:  # qhull fails on flat or degenerate point sets
        ok = False
    if not ok:
        raise RpoError(f"{where}: {shape.file} encloses no volume (its convex hull is flat or degenerate)")
    return mesh


def shape_symmetries(shape: Any) -> list[np.ndarray]:
    """Rotations ``S`` (4x4, in the object's frame, identity first) that map the shape onto
    itself, so that the poses ``G`` and ``G @ S`` look the same to the cameras and rest the
    same on a surface: a point-cloud planner cannot tell them apart, and a goal is reached
    at any of them.

    A cuboid and a cylinder (both centred on their frame's origin) have the half-turns
    about their three axes; a bottle (axis z) has the half-turn about its axis; a mesh has
    none. (Quarter-turns of cubes and the cylinder's turns about its axis by any angle are
    symmetries too; they are not listed.)"""
    turns = [np.eye(4)]
    if isinstance(shape, (Cuboid, Cylinder)):
        axes = [(1, 0, 0), (0, 1, 0), (0, 0, 1)]
    elif isinstance(shape, Bottle):
        axes = [(0, 0, 1)]
    else:
        axes = []
    for a in axes:
        turns.append(make_transform(np.diag([1.0 if k == 1 else -1.0 for k in a])))  # half-turn about a
    return turns

