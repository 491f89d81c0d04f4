"""YAML task files: the pydantic schema, loading, ``--set`` overrides and validation.

A task names the backend, the support surfaces, the object and its start pose, the goal,
the plan skeleton and the plugins to compose. Loading validates the whole file at once and
raises one :class:`~rpo_framework.errors.RpoError` that lists every problem by its YAML
path (``object.size: expected 3 positive numbers``). Unknown keys are errors.

The surfaces and shapes a task holds are the scene vocabulary of :mod:`rpo_framework.scene`
(pydantic models too, composed here); code that only reads a scene imports them from there.
The ``planner``, ``execution`` and ``perception`` sections are
:mod:`rpo_framework.task_settings`; reading the file and applying overrides is
:mod:`rpo_framework.yaml_input`; the checks that need more than the schema (poses on their
surfaces, plugin names) are :mod:`rpo_framework.task_checks`.

Example::

    name: pull_grasp
    backend: pybullet
    surfaces:
      - {name: table, kind: table}
    object:
      shape: {type: cuboid, size: [0.06, 0.08, 0.05]}
      start: {surface: table, xy: [0.35, -0.1], yaw_deg: 30}
    goal:
      stable: {surface: table, xy: [0.4, 0.05], yaw_deg: 0, rpy_deg: [90, 0, 0]}
    skeleton: [pull_right, grasp_reorient]
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Annotated, Any, Iterable, Literal, Mapping, Union

import numpy as np
import yaml
from pydantic import ConfigDict, Field, ValidationError, field_validator, model_validator

from ._checks import _Model, _numbers, _vector, _within
from .errors import RpoError
from .geometry import make_transform, rpy_to_matrix, invert

# The checks beyond the schema, the run-settings sections and the YAML reading live apart;
# every name stays importable from here.
from .task_checks import check_plugins, check_poses
from .task_settings import (  # noqa: F401
    MAX_TIMEOUT_S,
    ExecutionSettings,
    NoiseSettings,
    PerceptionSettings,
    PlannerSettings,
    VideoSettings,
)
from .yaml_input import (  # noqa: F401
    MAX_TASK_BYTES,
    MAX_YAML_DEPTH,
    MAX_YAML_NODES,
    _non_finite,
    _yaml_problem,
    apply_overrides,
    read_text_file,
    safe_load_yaml,
)

# The scene vocabulary the schema composes (surfaces, shapes, bounds); the names that the
# schema itself does not use stay importable from here for existing callers.
from .scene import (  # noqa: F401
    ANGLE_LIMIT_DEG,
    MAX_MESH_BYTES,
    OBJECT_SIDE_RANGE,
    POSITION_LIMIT,
    SURFACE_SIDE_RANGE,
    TABLE_CENTER_XY,
    TABLE_SIZE,
    TABLE_TOP_Z,
    Bottle,
    Cuboid,
    Cylinder,
    MeshShape,
    Shape,
    Surface,
    _ANG,
    _Degrees,
    _POS,
    object_mesh,
    shape_symmetries,
)


# ------------------------------------------------------------------------------- bounds
#
# What a task may ask for (docs/tasks.md, "Bounds"), beyond the scene's own bounds
# (:mod:`rpo_framework.scene`: sizes, positions, angles). Everything numeric must be finite
# (no .nan / .inf). The budgets' bound (MAX_TIMEOUT_S) is in rpo_framework.task_settings,
# the file and YAML bounds (MAX_TASK_BYTES, MAX_YAML_*) in rpo_framework.yaml_input.

#: Object mass, kg.
MASS_RANGE = (0.001, 5.0)
#: Skeleton steps.
MAX_SKELETON_STEPS = 100


def _finite_settings(v: Any) -> Any:
    found = _non_finite(v)
    if found:
        raise ValueError(found)
    return v


Vec3 = Annotated[list[float], Field(json_schema_extra={"len": 3})]



class PoseSpec(_Model):
    """An absolute world pose: ``position`` and either ``rpy_deg`` or ``quat`` (x, y, z, w)."""

    position: list[float]
    rpy_deg: list[float] | None = None
    quat: list[float] | None = None

    _position = field_validator("position", mode="before")(lambda cls, v: _vector(3, **_POS)(v))
    _rpy = field_validator("rpy_deg", mode="before")(lambda cls, v: None if v is None else _vector(3, **_ANG)(v))

    @field_validator("quat", mode="before")
    @classmethod
    def _quat(cls, v: Any) -> Any:
        if v is None:
            return v
        q = _vector(4)(v)
        if max(abs(x) for x in q) > 1e6:
            raise ValueError("expected a quaternion (x, y, z, w) of moderate numbers (normalised on use)")
        if np.linalg.norm(q) < 1e-9:
            raise ValueError("expected a non-zero quaternion (x, y, z, w)")
        return q

    @model_validator(mode="after")
    def _one_orientation(self) -> "PoseSpec":
        if self.rpy_deg is not None and self.quat is not None:
            raise ValueError("give rpy_deg or quat, not both")
        return self

    def matrix(self) -> np.ndarray:
        from .geometry import from_pose7

        if self.quat is not None:
            return from_pose7([*self.position, *self.quat])
        return make_transform(rpy_to_matrix(np.radians(self.rpy_deg or [0, 0, 0])), self.position)


class StablePoseSpec(_Model):
    """A pose resting on a surface: the body is first rotated by ``rpy_deg`` (which face
    is down), then by ``yaw_deg`` about the world z axis, placed at ``xy`` and lowered until
    it rests on the surface's top face."""

    surface: str
    xy: list[float]
    yaw_deg: _Degrees = 0.0
    rpy_deg: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0])

    _xy = field_validator("xy", mode="before")(lambda cls, v: _vector(2, **_POS)(v))
    _rpy = field_validator("rpy_deg", mode="before")(lambda cls, v: _vector(3, **_ANG)(v))


class ObjectSpec(_Model):
    shape: Shape
    start: Union[StablePoseSpec, PoseSpec]
    mass: float = Field(0.2, ge=MASS_RANGE[0], le=MASS_RANGE[1])
    friction: float = Field(0.5, ge=0.0, le=5.0)
    color: list[float] = Field(default_factory=lambda: [0.85, 0.2, 0.2, 1.0])

    @field_validator("color", mode="before")
    @classmethod
    def _color(cls, v: Any) -> Any:
        try:
            vals = _numbers(v, 4, "numbers")
        except ValueError:
            try:
                vals = [*_numbers(v, 3, "numbers"), 1.0]
            except ValueError:
                raise ValueError("expected 3 or 4 numbers in [0, 1] (r, g, b[, a])") from None
        return _within(vals, 0.0, 1.0, "each colour component")

    @field_validator("start", mode="before")
    @classmethod
    def _start_kind(cls, v: Any) -> Any:
        return _pick_pose_kind(v)

    @functools.cached_property
    def mesh(self):
        """The object's shape as a ``trimesh.Trimesh`` in its body frame (origin at the
        centre of its bounding box for primitives, the file's origin for meshes)."""
        return object_mesh(self.shape)

    model_config = ConfigDict(extra="forbid", ignored_types=(functools.cached_property,))


def _pick_pose_kind(v: Any) -> Any:
    if isinstance(v, dict):
        if "surface" in v:
            return StablePoseSpec.model_validate(v)
        if "position" in v:
            return PoseSpec.model_validate(v)
        raise ValueError("expected a stable pose (surface, xy, yaw_deg, rpy_deg) or a pose (position, rpy_deg | quat)")
    return v



# -------------------------------------------------------------------------------- goals


class RelativeGoal(_Model):
    """A transform applied to the start pose in the world frame: T_des = [R(rpy) | xyz]."""

    xyz: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy_deg: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0])

    _xyz = field_validator("xyz", mode="before")(lambda cls, v: _vector(3, **_POS)(v))
    _rpy = field_validator("rpy_deg", mode="before")(lambda cls, v: _vector(3, **_ANG)(v))


class GoalSpec(_Model):
    """Exactly one of ``pose`` (absolute), ``stable`` (on a surface) or ``relative``."""

    pose: PoseSpec | None = None
    stable: StablePoseSpec | None = None
    relative: RelativeGoal | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> "GoalSpec":
        given = [k for k in ("pose", "stable", "relative") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of pose, stable or relative")
        return self


# ------------------------------------------------------------------------ plugin choices


class SkeletonStep(_Model):
    """One step of the plan skeleton: a skill name and, optionally, the surface the object
    rests on after it (default: the one it is on)."""

    skill: str
    target: str | None = None


class SamplerChoice(_Model):
    default: str = "heuristic"
    per_skill: dict[str, str] = Field(default_factory=dict)
    settings: dict[str, dict[str, Any]] = Field(default_factory=dict)

    _settings = field_validator("settings")(lambda cls, v: _finite_settings(v))

    def for_skill(self, skill: str) -> str:
        return self.per_skill.get(skill, self.default)


class PreconditionChoice(_Model):
    name: str
    settings: dict[str, Any] = Field(default_factory=dict)

    _settings = field_validator("settings")(lambda cls, v: _finite_settings(v))


def _or_a_name(what: str, inside: tuple[str, ...] = ()):
    """JSON Schema of a list whose items may also be given as a bare name (the loader's
    shorthand ``- pull_right`` for ``- {skill: pull_right}``), for editors (``rpo schema``)."""

    def extra(schema: dict[str, Any]) -> None:
        node = schema
        for key in inside:
            node = node[key]
        node["items"] = {"anyOf": [{"type": "string", "description": f"a {what} name"}, node["items"]]}

    return extra


class Task(_Model):
    name: str
    description: str = ""
    backend: str = "pybullet"
    backend_settings: dict[str, Any] = Field(default_factory=dict)
    robot: Literal["yumi_palms"] = "yumi_palms"
    surfaces: list[Surface] = Field(default_factory=lambda: [Surface(name="table", kind="table")])
    object: ObjectSpec
    goal: GoalSpec
    skeleton: list[SkeletonStep] = Field(min_length=1, max_length=MAX_SKELETON_STEPS,
                                         json_schema_extra=_or_a_name("skill"))
    samplers: SamplerChoice = Field(default_factory=SamplerChoice)
    preconditions: dict[str, list[PreconditionChoice]] = Field(
        default_factory=dict, json_schema_extra=_or_a_name("precondition", inside=("additionalProperties",)))
    skill_settings: dict[str, dict[str, Any]] = Field(default_factory=dict)
    planner: PlannerSettings = Field(default_factory=PlannerSettings)
    execution: ExecutionSettings = Field(default_factory=ExecutionSettings)
    perception: PerceptionSettings = Field(default_factory=PerceptionSettings)

    _settings = field_validator("backend_settings", "skill_settings")(lambda cls, v: _finite_settings(v))

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not v.strip() or len(v) > 128 or any(c in v for c in "/\\") or not v.isprintable():
            raise ValueError("expected a short printable name (1-128 characters, no slashes); "
                             "it names the run's output folder")
        return v

    @field_validator("skeleton", mode="before")
    @classmethod
    def _steps(cls, v: Any) -> Any:
        if isinstance(v, list):
            return [{"skill": s} if isinstance(s, str) else s for s in v]
        return v

    @field_validator("preconditions", mode="before")
    @classmethod
    def _preconds(cls, v: Any) -> Any:
        if isinstance(v, dict):
            return {k: ([{"name": p} if isinstance(p, str) else p for p in lst] if isinstance(lst, list) else lst)
                    for k, lst in v.items()}
        return v

    @model_validator(mode="after")
    def _references(self) -> "Task":
        problems = []
        names = [s.name for s in self.surfaces]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            problems.append(f"surfaces: duplicate names {sorted(dup)}")
        known = set(names)
        refs = []
        if isinstance(self.object.start, StablePoseSpec):
            refs.append(("object.start.surface", self.object.start.surface))
        if self.goal.stable is not None:
            refs.append(("goal.stable.surface", self.goal.stable.surface))
        refs += [(f"skeleton.{i}.target", s.target) for i, s in enumerate(self.skeleton) if s.target]
        for where, ref in refs:
            if ref not in known:
                problems.append(f"{where}: unknown surface {ref!r} (surfaces: {', '.join(names)})")
        if problems:
            raise ValueError("; ".join(problems))
        return self

    # -------------------------------------------------------------------- derived poses

    def surface(self, name: str) -> Surface:
        for s in self.surfaces:
            if s.name == name:
                return s
        raise RpoError(f"unknown surface {name!r}; surfaces: {', '.join(s.name for s in self.surfaces)}")

    def resolve_pose(self, spec: Any) -> np.ndarray:
        """World pose of the object for a ``PoseSpec`` or a ``StablePoseSpec`` (resting on
        the surface's top face)."""
        if isinstance(spec, PoseSpec):
            return spec.matrix()
        surf = self.surface(spec.surface)
        R = rpy_to_matrix([0, 0, np.radians(spec.yaw_deg)]) @ rpy_to_matrix(np.radians(spec.rpy_deg))
        verts = np.asarray(self.object.mesh.vertices) @ R.T
        z = surf.top_z - verts[:, 2].min()
        T = make_transform(R, [spec.xy[0], spec.xy[1], z])
        if not surf.contains_xy(spec.xy):
            raise RpoError(f"pose at xy {spec.xy} is off the surface {surf.name!r}")
        return T

    def start_pose(self) -> np.ndarray:
        return self.resolve_pose(self.object.start)

    def goal_pose(self, start: np.ndarray | None = None) -> np.ndarray:
        start = self.start_pose() if start is None else start
        if self.goal.relative is not None:
            rel = make_transform(rpy_to_matrix(np.radians(self.goal.relative.rpy_deg)), self.goal.relative.xyz)
            return rel @ start
        return self.resolve_pose(self.goal.pose or self.goal.stable)

    def goal_poses(self, start: np.ndarray | None = None) -> list[np.ndarray]:
        """The goal pose and the poses equivalent to it under the object's symmetries
        (:func:`shape_symmetries`), the nominal one first."""
        goal = self.goal_pose(start)
        return [goal @ S for S in shape_symmetries(self.object.shape)]

    def desired_transform(self, start: np.ndarray | None = None) -> np.ndarray:
        """T_des: the world-frame transform that takes the start pose to the goal pose."""
        start = self.start_pose() if start is None else start
        return self.goal_pose(start) @ invert(start)

    def skill_names(self) -> list[str]:
        return [s.skill for s in self.skeleton]


# --------------------------------------------------------------------- loading and errors


def _format_loc(loc: tuple) -> str:
    parts = [str(p) for p in loc if not (isinstance(p, str) and p in _UNION_TAGS)]
    return ".".join(parts) if parts else "(top level)"


_UNION_TAGS = {"cuboid", "cylinder", "bottle", "mesh", "StablePoseSpec", "PoseSpec",
               "function-after[_fill(), Surface]", "function-before[_start_kind(), union[StablePoseSpec,PoseSpec]]"}


def _messages(err: ValidationError) -> list[str]:
    out = []
    for e in err.errors():
        loc = tuple(p for p in e["loc"] if not (isinstance(p, str) and ("[" in p or p in _UNION_TAGS)))
        msg = e["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check the spelling)"
        elif e["type"] == "missing":
            msg = "required key is missing"
        elif e["type"] == "union_tag_invalid":
            msg = f"unknown type {e.get('input', {}).get('type') if isinstance(e.get('input'), dict) else ''!r}; expected one of cuboid, cylinder, bottle, mesh"
        out.append(f"{_format_loc(loc)}: {msg}")
    return list(dict.fromkeys(out))

def parse_task(raw: Any, overrides: Iterable[str] | Mapping[str, Any] = (), source: str = "task") -> Task:
    """Validate a raw task mapping (after ``--set`` overrides) into a :class:`Task`."""
    if not isinstance(raw, dict):
        raise RpoError(f"{source}: invalid task", ["(top level): expected a mapping of keys to values"])
    raw = apply_overrides(raw, overrides)
    try:
        return Task.model_validate(raw)
    except ValidationError as err:
        raise RpoError(f"{source}: invalid task", _messages(err)) from None


def load_task(path: str | Path, overrides: Iterable[str] | Mapping[str, Any] = (), registry: Any = None) -> Task:
    """Read, validate and (given a registry) check plugin names of a YAML task file.

    Mesh paths are resolved relative to the task file.
    """
    path = Path(path)
    text = read_text_file(path)
    try:
        raw = safe_load_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise RpoError(f"{path}: invalid task", [f"not valid YAML{where}: {_yaml_problem(exc)}"]) from None
    task = parse_task(raw, overrides, source=str(path))
    shape = task.object.shape
    if isinstance(shape, MeshShape) and not Path(shape.file).is_absolute():
        shape.file = str((path.parent / shape.file).resolve())
    problems = check_poses(task)
    if registry is not None:
        try:
            check_plugins(task, registry, source=str(path))
        except RpoError as exc:
            problems = exc.problems + problems
    if problems:
        raise RpoError(f"{path}: invalid task", problems)
    return task


def task_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a task file, from the pydantic model: what
    ``rpo schema`` prints, for editors' YAML extensions. It checks the structure (keys,
    types, enumerations, numeric bounds); what needs the file's context (plugin names,
    surface references, poses on their surfaces) only ``rpo validate`` checks."""
    schema = Task.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "rpo task",
            "description": "An rpo task file (docs/tasks.md); check one fully with `rpo validate TASK`.",
            **{k: v for k, v in schema.items() if k not in ("title", "description")}}
