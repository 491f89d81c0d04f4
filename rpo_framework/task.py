"""YAML task files: the pydantic schema, loading, ``--set`` overrides and validation.

A task names the backend, the support surfaces, the object and its start pose, the goal,
the plan skeleton and the plugins to compose. Loading validates the whole file at once and
raises one :class:`~rpo_framework.errors.RpoError` that lists every problem by its YAML
path (``object.size: expected 3 positive numbers``). Unknown keys are errors.

The surfaces and shapes a task holds are the scene vocabulary of :mod:`rpo_framework.scene`
(pydantic models too, composed here); code that only reads a scene imports them from there.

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

import copy
import functools
from pathlib import Path
from typing import Annotated, Any, Iterable, Literal, Mapping, Union

import numpy as np
import yaml
from pydantic import ConfigDict, Field, ValidationError, field_validator, model_validator

from ._checks import _Model, _check_regular_file, _numbers, _os_reason, _short, _vector, _within
from .errors import RpoError
from .geometry import make_transform, rpy_to_matrix, invert
from .trial import SUCCESS_CM, SUCCESS_DEG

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
# (no .nan / .inf).

#: Object mass, kg.
MASS_RANGE = (0.001, 5.0)
#: Planning and replanning budgets, seconds (one day).
MAX_TIMEOUT_S = 86400.0
#: Task files larger than this are refused before parsing (mesh files: MAX_MESH_BYTES).
MAX_TASK_BYTES = 1 << 20
#: YAML nesting depth and number of values (after expanding anchors/aliases).
MAX_YAML_DEPTH = 50
MAX_YAML_NODES = 100_000
#: Skeleton steps.
MAX_SKELETON_STEPS = 100


def _non_finite(v: Any, where: str = "", depth: int = 0) -> str | None:
    """Where, in a tree of plain values, a float is nan or inf (``None`` when nowhere)."""
    if isinstance(v, float):
        return None if np.isfinite(v) else f"{where or 'value'}: not a finite number ({v})"
    if depth > MAX_YAML_DEPTH:
        return f"{where}: nested too deeply"
    items = v.items() if isinstance(v, dict) else enumerate(v) if isinstance(v, list) else ()
    for k, x in items:
        found = _non_finite(x, f"{where}.{k}" if where else str(k), depth + 1)
        if found:
            return found
    return None


def _finite_settings(v: Any) -> Any:
    found = _non_finite(v)
    if found:
        raise ValueError(found)
    return v


_Seconds = Annotated[float, Field(gt=0, le=MAX_TIMEOUT_S)]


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


class PlannerSettings(_Model):
    k_max: int = Field(10, ge=1, le=1000)
    timeout_s: _Seconds = 300.0
    seed: int = Field(0, ge=0, le=2**63 - 1)


class VideoSettings(_Model):
    """The run's video, ``execution.mp4`` (``execution.gif`` where OpenCV is not installed):
    the overview camera's picture every ``speed / fps`` seconds of simulated time, played
    at ``fps`` (``speed`` 3: three times as fast as the robot moved), the step and phase written
    on each frame. ``execution.video: false`` (or ``rpo run --no-video``) turns it off."""

    enabled: bool = True
    width: int = Field(288, ge=16, le=1920)
    height: int = Field(216, ge=16, le=1080)
    fps: float = Field(8.0, gt=0, le=60)
    speed: float = Field(3.0, gt=0, le=100)
    format: Literal["auto", "mp4", "gif"] = "auto"


class ExecutionSettings(_Model):
    success_cm: float = Field(SUCCESS_CM, gt=0, le=100)
    success_deg: float = Field(SUCCESS_DEG, gt=0, le=180)
    #: Before each step after the first, look again; when the object is further than
    #: replan_cm / replan_deg from where the plan expects it, plan the rest anew.
    replan: bool = True
    replan_cm: float = Field(1.5, gt=0, le=100)
    replan_deg: float = Field(5.0, gt=0, le=180)
    replan_timeout_s: _Seconds = 60.0
    max_replans: int = Field(3, ge=0, le=100)
    video: VideoSettings = Field(default_factory=VideoSettings)

    @field_validator("video", mode="before")
    @classmethod
    def _video_switch(cls, v: Any) -> Any:
        return {"enabled": v} if isinstance(v, bool) else v


class NoiseSettings(_Model):
    """Depth noise: axial sigma = axial_base + axial_quadratic * z^2 (metres), lateral
    pixel jitter sigma (pixels), depth quantisation step (metres, 0 = none)."""

    enabled: bool = False
    axial_base: float = Field(0.0012, ge=0, le=0.1)
    axial_quadratic: float = Field(0.0019, ge=0, le=1.0)
    lateral_px: float = Field(0.5, ge=0, le=50)
    quantization: float = Field(0.001, ge=0, le=0.1)


class PerceptionSettings(_Model):
    width: int = Field(640, ge=16, le=4096)
    height: int = Field(480, ge=16, le=4096)
    fov_deg: float = Field(60.0, gt=1, lt=179)
    n_points: int = Field(100, ge=8, le=100_000)
    noise: NoiseSettings = Field(default_factory=NoiseSettings)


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




class _BoundedLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses documents nested deeper than
    :data:`MAX_YAML_DEPTH` or holding more than :data:`MAX_YAML_NODES` values once
    anchors/aliases are expanded ("billion laughs"), aliases that refer to themselves and
    a key given twice in one mapping."""

    def __init__(self, stream: Any):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise yaml.composer.ComposerError(None, None, f"nested deeper than {MAX_YAML_DEPTH} levels",
                                                  self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key, _ in node.value:
                if isinstance(key, yaml.ScalarNode) and key.tag != "tag:yaml.org,2002:merge":
                    if (key.tag, key.value) in seen:
                        raise yaml.constructor.ConstructorError(None, None, f"duplicate key {_short(key.value)}",
                                                                key.start_mark)
                    seen.add((key.tag, key.value))
        return super().construct_mapping(node, deep)

    def get_single_node(self) -> Any:
        node = super().get_single_node()
        if node is not None:
            _check_node_graph(node)
        return node


def _check_node_graph(root: Any) -> None:
    """Size and depth of a composed YAML document as the tree its aliases expand to."""
    def kids(node: Any) -> list:
        if isinstance(node, yaml.SequenceNode):
            return list(node.value)
        if isinstance(node, yaml.MappingNode):
            return [x for pair in node.value for x in pair]
        return []

    def fail(problem: str, node: Any) -> None:
        raise yaml.composer.ComposerError(None, None, problem, node.start_mark)

    done: dict[int, tuple[int, int]] = {}
    active: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, finished = stack.pop()
        nid = id(node)
        if finished:
            children = kids(node)
            size = 1 + sum(done[id(k)][0] for k in children)
            depth = 1 + max((done[id(k)][1] for k in children), default=0)
            active.discard(nid)
            done[nid] = (size, depth)
            if size > MAX_YAML_NODES:
                fail(f"more than {MAX_YAML_NODES} values once anchors and aliases are expanded", node)
            if depth > MAX_YAML_DEPTH:
                fail(f"nested deeper than {MAX_YAML_DEPTH} levels once aliases are expanded", node)
            continue
        if nid in done:
            continue
        active.add(nid)
        stack.append((node, True))
        for k in kids(node):
            if id(k) in active:
                fail("an alias refers to a value that contains it", k)
            if id(k) not in done:
                stack.append((k, False))


def safe_load_yaml(text: str) -> Any:
    """``yaml.safe_load`` with bounded nesting and alias expansion (see :class:`_BoundedLoader`)."""
    loader = _BoundedLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def read_text_file(path: Path, what: str = "task file", max_bytes: int = MAX_TASK_BYTES) -> str:
    """The text of a user's file (``what`` names it in messages): a regular UTF-8 file of
    at most ``max_bytes``; anything else is one :class:`RpoError` (binary data, not UTF-8,
    a directory, unreadable, too large)."""
    path = Path(path)
    _check_regular_file(path, max_bytes, what, missing=f"{what} not found: {path}")
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise RpoError(f"{what} {path}: cannot be read ({_os_reason(exc)})") from None
    if len(data) > max_bytes:
        raise RpoError(f"{what} {path} is too large (at most {max_bytes / 2**20:g} MiB)")
    if b"\x00" in data:
        raise RpoError(f"{path}: not a {what} (binary data; expected YAML text)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RpoError(f"{path}: not a {what} (not UTF-8 text: byte 0x{data[exc.start]:02x} at offset "
                       f"{exc.start}; expected YAML text)") from None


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


def _yaml_problem(exc: yaml.YAMLError) -> str:
    problem = str(getattr(exc, "problem", None) or exc)
    return problem if len(problem) <= 200 else problem[:197] + "..."


def apply_overrides(raw: dict, overrides: Iterable[str] | Mapping[str, Any]) -> dict:
    """Apply overrides to a raw task dict: ``dotted.key=value`` strings (values parsed as
    YAML, as ``--set`` gives them) or a mapping of dotted keys to values (used as they are).
    List items are addressed by index (``skeleton.0``). Every bad override is reported in
    one :class:`RpoError`."""
    data = copy.deepcopy(raw)
    problems = []
    label = "override" if isinstance(overrides, Mapping) else "--set"
    items = overrides.items() if isinstance(overrides, Mapping) else (overrides or ())
    for item in items:
        if label == "override":
            key, value = str(item[0]), copy.deepcopy(item[1])
        else:
            if "=" not in item:
                problems.append(f"--set {item!r}: expected dotted.key=value")
                continue
            key, _, text = item.partition("=")
            try:
                value = safe_load_yaml(text) if text.strip() else ""
            except yaml.YAMLError as exc:
                problems.append(f"--set {key}: value is not valid YAML ({_yaml_problem(exc)})")
                continue
        found = _non_finite(value, key.strip())
        if found:
            problems.append(f"{label} {found}")
            continue
        parts = key.strip().split(".")
        node: Any = data
        try:
            for p in parts[:-1]:
                if isinstance(node, list):
                    node = node[int(p)]
                else:
                    node = node.setdefault(p, {})
                    if not isinstance(node, (dict, list)):
                        raise KeyError(p)
            last = parts[-1]
            if isinstance(node, list):
                node[int(last)] = value
            else:
                node[last] = value
        except (KeyError, IndexError, ValueError, TypeError):
            problems.append(f"{label} {key}: no such place in the task")
    if problems:
        raise RpoError(f"invalid {label} override", problems)
    return data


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


def check_poses(task: Task) -> list[str]:
    """Problems with the start and goal poses: mesh files that cannot be read, poses off
    their surface, a goal over no surface at all."""
    problems = []
    if isinstance(task.object.shape, MeshShape):
        try:
            task.object.mesh
        except RpoError as exc:
            return [str(exc)]
    try:
        start = task.start_pose()
    except RpoError as exc:
        return [f"object.start: {exc}" if not str(exc).startswith("object.") else str(exc)]
    try:
        goal = task.goal_pose(start)
    except RpoError as exc:
        return [f"goal: {exc}"]
    if not any(s.contains_xy(goal[:2, 3]) for s in task.surfaces):
        problems.append(f"goal: the goal position {np.round(goal[:3, 3], 3).tolist()} is off every surface")
    return problems


def check_plugins(task: Task, registry: Any, source: str = "task") -> None:
    """Check every plugin a task names against the registry; report all unknown names."""
    problems = []

    def need(kind: str, name: str, where: str) -> None:
        if not registry.has(kind, name):
            avail = ", ".join(registry.names(kind)) or "none"
            problems.append(f"{where}: unknown {kind} {name!r} (available: {avail})")

    need("backend", task.backend, "backend")
    for i, step in enumerate(task.skeleton):
        need("skill", step.skill, f"skeleton.{i}.skill")
    need("sampler", task.samplers.default, "samplers.default")
    for skill, name in task.samplers.per_skill.items():
        need("sampler", name, f"samplers.per_skill.{skill}")
        need("skill", skill, f"samplers.per_skill.{skill}")
    for skill, lst in task.preconditions.items():
        need("skill", skill, f"preconditions.{skill}")
        for j, p in enumerate(lst):
            need("precondition", p.name, f"preconditions.{skill}.{j}.name")
    # each plugin's settings against its settings model (rpo_framework.settings)
    for skill, given in task.skill_settings.items():
        problems += registry.settings_problems("skill", skill, given, f"skill_settings.{skill}")
    for name, given in task.samplers.settings.items():
        problems += registry.settings_problems("sampler", name, given, f"samplers.settings.{name}")
    for skill, lst in task.preconditions.items():
        for j, p in enumerate(lst):
            problems += registry.settings_problems("precondition", p.name, p.settings,
                                                   f"preconditions.{skill}.{j}.settings")
    if problems:
        raise RpoError(f"{source}: invalid task", list(dict.fromkeys(problems)))
