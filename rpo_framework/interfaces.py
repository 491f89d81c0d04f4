"""Abstract interfaces and value types shared by the core and every plugin.

Conventions (see DESIGN.md):

* Poses and transforms are 4x4 homogeneous ``numpy`` arrays (float64) in the world frame
  (z up, table top at z = 0.1). 7-vectors are ``(x, y, z, qx, qy, qz, qw)``;
  :mod:`rpo_framework.geometry` is the one place that converts.
* ``T_o`` is a *relative* object transform applied in the world frame: a cloud ``X`` becomes
  ``T_o @ X``. ``T_pc`` is the world pose of a palm tip frame (``yumi_tip_*``) at first
  contact. The gel pad's outward normal is the tip frame's ``-y`` axis: at contact the
  object lies on the ``-y`` side of ``T_pc`` and the palm presses along ``-y``.
* Arms are named ``"left"`` and ``"right"``.
* Every random draw uses a ``numpy.random.Generator`` handed down from the task seed.
"""

from __future__ import annotations

import abc
import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, ClassVar, ContextManager, Hashable, Literal, Sequence

import numpy as np

if TYPE_CHECKING:
    from .motion import CartesianMotion
    from .scene import Surface

Arm = Literal["left", "right"]
ARMS: tuple[Arm, Arm] = ("left", "right")

#: Axis index of the tip frame normal to the gel pad. The pad's outward normal is ``-y``
#: of the tip frame, so ``-T_pc[:3, 1]`` points from the palm into the object.
PALM_NORMAL_AXIS = 1


# ----------------------------------------------------------------------------- value types


class FailureMode(str, enum.Enum):
    """Why a sample was rejected; the planner counts samples by these."""

    PRECONDITION = "precondition"
    COLLIDING_START = "colliding_start"
    COLLIDING_GOAL = "colliding_goal"
    INFEASIBLE_PATH = "infeasible_path"
    NO_SAMPLE = "no_sample"  # the sampler returned fewer proposals than asked for


@dataclass(frozen=True)
class SkillParams:
    """One proposal for a skill: subgoal, contacts and (optionally) the contact mask.

    Attributes:
        T_o: 4x4 relative object transform (world frame).
        T_pc: contact pose of each palm used, keyed by arm name.
        mask: optional boolean array over the (downsampled) cloud: points that end on
            the support surface after ``T_o``.
        target_surface: name of the surface the object rests on after the skill.
        info: free-form diagnostics from the sampler.
    """

    T_o: np.ndarray
    T_pc: dict[str, np.ndarray]
    mask: np.ndarray | None = None
    target_surface: str | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def with_subgoal(self, T_o: np.ndarray) -> "SkillParams":
        return SkillParams(T_o=np.asarray(T_o, float), T_pc=self.T_pc, mask=self.mask,
                           target_surface=self.target_surface, info=self.info)


@dataclass(frozen=True)
class CloudState:
    """The object's point cloud at one node of the search.

    ``points`` is the dense segmented cloud, ``points_ds`` its fixed-size downsampled
    version (N = 100 for learned models), ``T_from_root`` the accumulated transform from
    the observed cloud, so that ``points == transform(T_from_root, root.points)``.
    Samplers may cache per-object work keyed by :meth:`root_key` and move it with
    ``T_from_root`` instead of recomputing it.
    """

    points: np.ndarray
    points_ds: np.ndarray
    T_from_root: np.ndarray
    root_id: int = 0
    surface: str | None = None  # surface the object is believed to rest on

    @classmethod
    def from_observation(cls, observation: "Observation", root_id: int = 0, surface: str | None = None) -> "CloudState":
        """The root of a search: the observed object cloud (dense and downsampled) as it is,
        ``T_from_root`` the identity. ``root_id`` names the observed object for per-object
        caches (see :meth:`root_key`); ``surface`` is where it is believed to rest."""
        return cls(points=observation.object_points, points_ds=observation.object_points_ds, T_from_root=np.eye(4),
                   root_id=root_id, surface=surface)

    def root_key(self) -> tuple:
        """Identifies the observed (root) cloud this node's cloud was moved from: ``root_id``,
        the point count and three of the root cloud's points (two observations that share an
        id and a size still differ)."""
        from .geometry import invert, transform_points

        P = self.points
        probe = transform_points(invert(self.T_from_root), P[[0, len(P) // 2, -1]]) if len(P) else np.zeros((0, 3))
        return (self.root_id, len(P), tuple(np.round(probe.ravel(), 6)))

    def transformed(self, T: np.ndarray, surface: str | None = None) -> "CloudState":
        from .geometry import transform_points

        return CloudState(
            points=transform_points(T, self.points),
            points_ds=transform_points(T, self.points_ds),
            T_from_root=np.asarray(T, float) @ self.T_from_root,
            root_id=self.root_id,
            surface=surface if surface is not None else self.surface,
        )


@dataclass(frozen=True)
class Feasibility:
    """Result of FeasibleMotion: ``ok`` or the failure mode and a human-readable reason."""

    ok: bool
    mode: FailureMode | None = None
    reason: str = ""
    stage: int = 0  # 1: start/goal collisions checked, 2: full path checked
    motion: CartesianMotion | None = None  # the checked motion with its joint path, reused by execution

    @classmethod
    def success(cls, motion: CartesianMotion | None = None) -> "Feasibility":
        return cls(ok=True, stage=2, motion=motion)

    @classmethod
    def failure(cls, mode: FailureMode, reason: str, stage: int) -> "Feasibility":
        return cls(ok=False, mode=mode, reason=reason, stage=stage)


@dataclass(frozen=True)
class PreconditionResult:
    ok: bool
    reason: str = ""


@dataclass
class Observation:
    """What the cameras see: segmented object cloud and one cloud per surface."""

    object_points: np.ndarray  # (M, 3) fused, segmented, dense
    object_points_ds: np.ndarray  # (N, 3) uniformly downsampled
    surface_points: dict[str, np.ndarray]  # surface name -> (K, 3)
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class JointTrajectory:
    """A time-parametrised trajectory of both arms.

    ``q`` has shape ``(T, 14)``: the 7 left joints then the 7 right joints, in the robot's
    ``arm_joint_order``; ``dt`` is the time between waypoints in seconds.
    """

    q: np.ndarray
    dt: float = 0.02
    label: str = ""


@dataclass
class ExecutionResult:
    """Outcome of executing a skill (or a trajectory) in physics."""

    ok: bool
    object_pose_before: np.ndarray | None = None
    object_pose_after: np.ndarray | None = None
    achieved_T_o: np.ndarray | None = None
    error_cm: float = float("nan")
    error_deg: float = float("nan")
    contact_kept: bool = True
    reason: str = ""
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class CollisionReport:
    """Result of a collision query at one configuration."""

    collides: bool
    pairs: list[tuple[str, str]] = field(default_factory=list)

    def __bool__(self) -> bool:  # truthy when colliding
        return self.collides


# ------------------------------------------------------------------------ plugin interfaces


class Robot(abc.ABC):
    """Kinematics and collision queries of the bimanual robot in the current scene.

    A configuration ``q`` is a ``(14,)`` array: left arm joints then right arm joints
    (``arm_slice(arm)`` selects one arm). The palm compliance joints are not part of it.

    Besides the abstract queries, a robot has optional capabilities that FeasibleMotion and
    the skills use (see "optional capabilities" below): each is declared here with a
    default that works for any robot (slower, or answering that the robot cannot), and a
    robot overrides those it can do better (both shipped backends override all of them).
    """

    arms: ClassVar[tuple[str, ...]] = ARMS

    #: A hashable, equal for robots with the same kinematics and joint limits (FeasibleMotion
    #: identifies each arm's :class:`~rpo_framework.kinematics.ArmModel` once per key instead
    #: of once per robot object). By default ``None``: no sharing across robots.
    kinematics_key: Hashable | None = None

    @staticmethod
    def arm_slice(arm: str) -> slice:
        return slice(0, 7) if arm == "left" else slice(7, 14)

    @abc.abstractmethod
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limits, ``(14,)`` each."""

    @abc.abstractmethod
    def home(self) -> np.ndarray:
        """The home configuration ``(14,)``."""

    @abc.abstractmethod
    def fk(self, arm: str, q_arm: np.ndarray) -> np.ndarray:
        """World pose (4x4) of the arm's tip frame at the 7 joint values ``q_arm``."""

    @abc.abstractmethod
    def ik(self, arm: str, T_tip: np.ndarray, seed: np.ndarray | None = None) -> np.ndarray | None:
        """Joint values (7,) that put the tip at ``T_tip``, within limits and verified by
        FK (2 mm / 2 deg), seeded from ``seed``; ``None`` when unreachable."""

    @abc.abstractmethod
    def in_collision(self, q: np.ndarray, allow: Sequence[tuple[str, str]] = (),
                     check_object: bool = True) -> CollisionReport:
        """Collisions of the robot at ``q`` with the surfaces, the object and itself.

        ``allow`` names pairs that may touch, e.g. ``("palm_right", "object")``; names are
        ``"arm_left"``, ``"arm_right"``, ``"palm_left"``, ``"palm_right"``, ``"object"``,
        ``"robot_body"`` and the surface names.
        """

    @abc.abstractmethod
    def path_in_collision(self, path: np.ndarray, allow: Sequence[tuple[str, str]] = (),
                          check_object: bool = True, max_step: float = 0.05) -> CollisionReport:
        """Check a joint path ``(T, 14)`` by interpolating at most ``max_step`` rad apart."""

    @abc.abstractmethod
    def plan_transit(self, arm: str, q_start: np.ndarray, q_goal: np.ndarray,
                     timeout: float = 2.0, check_object: bool = True) -> np.ndarray | None:
        """Collision-free joint path ``(T, 14)`` moving only ``arm`` (OMPL RRTConnect and
        simplification); ``None`` when none is found within ``timeout``."""

    # ------------------------------------------------------------ optional capabilities

    def ik_seeded(self, arm: str, T_tip: np.ndarray, seed: np.ndarray) -> np.ndarray | None:
        """A purely local IK solve from ``seed`` (no restarts from other seeds), which
        FeasibleMotion tracks Cartesian paths with. By default :meth:`ik` from ``seed``."""
        return self.ik(arm, T_tip, seed)

    def ik_local(self, poses: dict[str, np.ndarray],
                 seeds: dict[str, np.ndarray]) -> dict[str, np.ndarray | None]:
        """:meth:`ik_seeded` of several arms (``{arm: q or None}``), which a robot may solve
        in one batched call. By default one :meth:`ik_seeded` per arm."""
        return {arm: self.ik_seeded(arm, poses[arm], seeds[arm]) for arm in poses}

    def ik_batch(self, arm: str, T_tip: np.ndarray, seeds: np.ndarray, iters: int = 46,
                 patience: int = 6) -> np.ndarray:
        """Batched damped least squares towards ``T_tip`` from every row of ``seeds``
        ``(B, 7)``: the converged configurations ``(K, 7)`` in seed order, not verified
        (FeasibleMotion's global IK polishes each with :meth:`ik_seeded` unless
        :meth:`ik_batch_exact`). Once a row converges the others get ``patience`` more
        iterations, ``iters`` in all. By default the numpy solver of the arm's identified
        :class:`~rpo_framework.kinematics.ArmModel` (only called for arms that have one)."""
        from .kinematics import arm_model

        model = arm_model(self, arm)
        if model is None:
            raise NotImplementedError(f"ik_batch: the {arm} arm's kinematics could not be identified from fk")
        return model.solve(T_tip, seeds, iters - patience, patience)

    def ik_batch_exact(self, arm: str) -> bool:
        """Whether every configuration :meth:`ik_batch` returns is one :meth:`ik_seeded`
        would return unchanged (so it needs no polishing). By default ``False``."""
        return False

    def jacobian(self, arm: str, q_arm: np.ndarray) -> np.ndarray | None:
        """The ``(6, 7)`` geometric Jacobian of the tip at ``q_arm`` (world frame, linear
        rows first). By default ``None``: callers use the arm's identified
        :class:`~rpo_framework.kinematics.ArmModel`, or finite differences of :meth:`fk`."""
        return None

    def object_at(self, T: np.ndarray) -> ContextManager[None] | None:
        """A context manager under which collision queries see the object at world pose
        ``T`` instead of where it is. By default ``None``: this robot's queries always see
        the simulated object, and FeasibleMotion moves it (``Backend.set_object_pose``)
        inside a ``snapshot()``/``restore()`` pair instead."""
        return None

    def compliance_travel(self, arm: str) -> float:
        """How far (m) the palm of ``arm`` gives way along its normal before it is rigid.
        By default the project's robot description's
        (:func:`rpo_framework.robot.compliance_travel`)."""
        from .robot import compliance_travel

        return compliance_travel(arm)


class Backend(abc.ABC):
    """A physics simulator that can build a task's scene, see it and execute in it."""

    name: ClassVar[str]

    #: Set while an execution is recorded (the run's video, :mod:`rpo_framework.recording`);
    #: a backend that supports it calls ``physics_listener(dt)`` after every physics step
    #: of :meth:`execute` and :meth:`step` (``dt``: the step length, seconds). A backend
    #: that never calls it still gets recorded, with one video frame per call.
    physics_listener: Callable[[float], None] | None = None

    @abc.abstractmethod
    def build_scene(self, task: Any) -> None:
        """Create the robot, surfaces and object of ``task`` (an :class:`rpo_framework.task.Task`)."""

    @abc.abstractmethod
    def reset(self, seed: int | None = None) -> None:
        """Put the world back to the scene's start state."""

    @abc.abstractmethod
    def observe(self) -> Observation:
        """Render the cameras and return the segmented clouds."""

    @abc.abstractmethod
    def object_pose(self) -> np.ndarray: ...

    @abc.abstractmethod
    def set_object_pose(self, T: np.ndarray) -> None: ...

    @property
    @abc.abstractmethod
    def robot(self) -> Robot: ...

    @abc.abstractmethod
    def surfaces(self) -> dict[str, Any]:
        """Surface name -> geometric description (``Surface`` of the task, world frame)."""

    @abc.abstractmethod
    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        """Run a joint trajectory under position control, with the palm compliance active."""

    @abc.abstractmethod
    def robot_configuration(self) -> np.ndarray:
        """Current joint values (14,)."""

    @abc.abstractmethod
    def set_robot_configuration(self, q: np.ndarray) -> None:
        """Teleport the robot's joints (for resets and checks, never the object)."""

    @abc.abstractmethod
    def step(self, seconds: float) -> None:
        """Advance the simulation holding the current joint targets."""

    @abc.abstractmethod
    def contacts(self, a: str, b: str) -> int:
        """Number of contact points between two named bodies (see ``Robot.in_collision``)."""

    def contact_force(self, a: str, b: str) -> float:
        """Summed normal force (N) between two named bodies over the last physics step. The
        palm skills' guarded press (``guarded_press``, :mod:`rpo_framework.grip`) reads it;
        a backend that cannot measure forces leaves this default, and its palm skills need
        ``guarded_press: false``."""
        from .errors import RpoError

        raise RpoError(f"backend {self.name!r} does not measure contact forces: set the skill setting "
                       "guarded_press to false to press open-loop")

    @abc.abstractmethod
    def snapshot(self) -> Any: ...

    @abc.abstractmethod
    def restore(self, snapshot: Any) -> None: ...

    def render(self, width: int = 640, height: int = 480) -> np.ndarray | None:
        """An RGB picture of the scene (H, W, 3) uint8, or ``None`` if the backend cannot."""
        return None

    def draw(self, points: Sequence[tuple[np.ndarray, Sequence[float]]] = (), frames: Sequence[np.ndarray] = ()) -> None:
        """Show debug shapes in the backend's viewer (``backend_settings.gui``), replacing
        those shown before: ``points`` as (N×3 world points, RGB in [0, 1]) pairs, ``frames``
        as 4×4 world poses drawn as short axes (x red, y green, z blue). The session shows
        each step's planned clouds and palm contacts before executing it. Without a viewer
        (this default) nothing is drawn."""

    def video_frame(self, width: int, height: int) -> np.ndarray | None:
        """A frame of the run's video (H, W, 3) uint8 from the overview camera, or ``None``
        when the backend cannot film (then ``no_video_reason`` may say why). Called many
        times a second of simulated time: :meth:`render` unless that is too slow."""
        return self.render(width, height)

    def close(self) -> None:
        """Release the simulator."""


class Skill(abc.ABC):
    """A manipulation primitive that keeps sticking contact with the object.

    Subclasses declare ``name``, the ``arms`` they use and whether their subgoals live in
    ``"SE2"`` (planar, on the surface) or ``"SE3"``.
    """

    name: ClassVar[str]
    arms: ClassVar[tuple[str, ...]]
    subgoal_space: ClassVar[Literal["SE2", "SE3"]]
    #: The skill's settings model (a :class:`~rpo_framework.settings.PluginSettings`);
    #: ``None``: the keyword arguments are kept as they are.
    Settings: ClassVar[type | None] = None

    def __init__(self, **settings: Any):
        self.config, self.settings = _settings(self, "skill", settings)

    @abc.abstractmethod
    def feasible(self, params: SkillParams, cloud: CloudState, backend: Backend) -> Feasibility:
        """FeasibleMotion in two stages (start/goal collisions, then the whole path).

        Must leave the world exactly as it found it.
        """

    @abc.abstractmethod
    def execute(self, params: SkillParams, cloud: CloudState, backend: Backend,
                feasibility: Feasibility | None = None) -> ExecutionResult:
        """Execute in physics; the object moves only through frictional contact."""

    def refuse_subgoal(self, T_o: np.ndarray, cloud: CloudState) -> str | None:
        """Why this skill can never move the object of ``cloud`` by ``T_o``, whatever the
        contacts (a pull asked to tilt it, say), or ``None`` where it might.

        Judged from the transform and the cloud alone, without the robot, so it is cheap:
        the planner asks it of every node that is one step from the end, and drops the
        nodes from which no goal pose can be reached (no sample is drawn for them). The
        default refuses nothing."""
        return None


@dataclass
class SampleContext:
    """What a sampler may know beyond the cloud.

    Attributes:
        step: index of the skeleton step (0-based); ``last`` when it is the final one.
        rng: the planner's generator; samplers draw only from it.
        surfaces: surface name -> :class:`~rpo_framework.scene.Surface` (geometry of the
            support surfaces, world frame).
        surface_points: surface name -> observed surface cloud (ICP targets).
        target_surface: the name of the surface the object must rest on after this step.
            The planner resolves it once per node (the step's target, else the surface the
            node's cloud rests on, else the table); other callers name it (default: the table).
        fixed_subgoal: on the final step, the analytic ``T_o`` the planner will use;
            samplers may use it to choose compatible contacts.
        backend: the backend, for samplers that are allowed privileged state (``oracle``).
    """

    step: int
    last: bool
    rng: np.random.Generator
    surfaces: dict[str, Surface] = field(default_factory=dict)
    surface_points: dict[str, np.ndarray] = field(default_factory=dict)
    target_surface: str = "table"
    fixed_subgoal: np.ndarray | None = None
    backend: Backend | None = None


class Sampler(abc.ABC):
    """Proposes skill parameters from a point cloud, in batches."""

    name: ClassVar[str]
    #: The sampler's settings model (a :class:`~rpo_framework.settings.PluginSettings`);
    #: ``None``: the keyword arguments are kept as they are.
    Settings: ClassVar[type | None] = None

    def __init__(self, **settings: Any):
        self.config, self.settings = _settings(self, "sampler", settings)

    @abc.abstractmethod
    def sample(self, cloud: CloudState, skill: Skill, context: SampleContext, n: int) -> list[SkillParams]:
        """Return up to ``n`` proposals for ``skill`` on ``cloud``."""


class Precondition(abc.ABC):
    """A cheap test on a node's cloud before any sampling (e.g. the object is on the table).

    A precondition is a function of the node's cloud and the step's context: the planner
    checks the start once against the first step's preconditions and fails at once when
    one refuses it (the start is the only node that step ever pops)."""

    name: ClassVar[str]
    #: The precondition's settings model (a :class:`~rpo_framework.settings.PluginSettings`);
    #: ``None``: the keyword arguments are kept as they are.
    Settings: ClassVar[type | None] = None

    def __init__(self, **settings: Any):
        self.config, self.settings = _settings(self, "precondition", settings)

    @abc.abstractmethod
    def check(self, cloud: CloudState, context: SampleContext) -> PreconditionResult: ...


def _settings(plugin: Any, kind: str, given: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """A plugin's settings: validated into its ``Settings`` model (raising an
    :class:`~rpo_framework.errors.RpoError` that names every problem) and as a dict, or,
    without a model, ``(None, given)``."""
    if plugin.Settings is None:
        return None, given
    from .settings import validate_settings

    config = validate_settings(plugin.Settings, given, f"{kind} {plugin.name!r}")
    return config, config.model_dump()
