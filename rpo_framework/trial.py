"""One single-skill trial: propose, check in order, execute the first feasible, measure.

The loop every single-skill experiment shares (``rpo datagen``'s attempts,
``rpo eval single-step``, ``benchmarks/skills.py``): a sampler proposes ``n`` parameter
sets in one batched call, they are checked in order with the skill's FeasibleMotion, the
first feasible one is executed in physics and the object's motion is measured against
the *requested* subgoal. :func:`attempt` does it once and returns a :class:`TrialResult`
holding everything the callers record (datagen keeps the executed sample, the benchmark
times every check, the evaluation counts).

The scene set-up is shared as well: :func:`skill_scene` builds a one-object task
(:func:`single_skill_task`) in a fresh backend, resets it with a seed and observes it.

    with skill_scene(single_skill_task("pull_right", size, start), seed=3) as scene:
        result = attempt(skill, sampler, scene.cloud, scene.backend, scene.context(rng), 15)
        if result.executed and result.execution.reached(SUCCESS_CM, SUCCESS_DEG):
            ...
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

import numpy as np

from .geometry import invert, pose_error
from .interfaces import (Backend, CloudState, ExecutionResult, Feasibility, Observation, SampleContext, Sampler,
                         Skill, SkillParams)

#: The paper's success thresholds: a skill succeeds when the object ends within 3 cm and
#: 20 degrees of where it was asked to go (the skills' ``success_cm`` / ``success_deg``
#: defaults, the task's ``execution`` section, datagen and both evaluations).
SUCCESS_CM: float = 3.0
SUCCESS_DEG: float = 20.0


# -------------------------------------------------------------------------------- scene


def single_skill_task(skill: str, size: list[float], start: dict[str, Any], name: str = "single-skill",
                      backend: str = "pybullet", sampler: str = "oracle") -> dict[str, Any]:
    """The raw task dict of a one-step problem: a cuboid of ``size`` (m) at the stable
    ``start`` pose (``{"surface", "xy", "yaw_deg", "rpy_deg"}``) on the table, skeleton
    ``[skill]``, no goal of its own (the sampler proposes the subgoal)."""
    return {"name": name, "backend": backend,
            "surfaces": [{"name": "table", "kind": "table"}],
            "object": {"shape": {"type": "cuboid", "size": [float(s) for s in size]}, "start": dict(start)},
            "goal": {"relative": {}}, "skeleton": [skill], "samplers": {"default": sampler}}


@dataclass
class SkillScene:
    """A built, reset and observed scene (see :func:`skill_scene`)."""

    task: Any
    backend: Backend
    observation: Observation
    cloud: CloudState

    def context(self, rng: np.random.Generator, target_surface: str = "table") -> SampleContext:
        """The sampling context of step 0 (not the last step: the sampler picks the subgoal)."""
        return SampleContext(step=0, last=False, rng=rng, surfaces={s.name: s for s in self.task.surfaces},
                             surface_points=self.observation.surface_points, target_surface=target_surface,
                             backend=self.backend)


@contextlib.contextmanager
def skill_scene(task: Any, seed: int, registry: Any = None, root_id: int = 0) -> Iterator[SkillScene]:
    """Build ``task`` (a :class:`~rpo_framework.task.Task` or a raw task dict) in a fresh
    backend, ``reset(seed)``, observe, and yield a :class:`SkillScene`; the backend is
    closed on exit. ``root_id`` names the observed object for samplers that cache
    per-object models (the heuristic's normals and planes): give every scene its own."""
    from .registry import get_registry
    from .task import Task, parse_task

    reg = registry or get_registry()
    if not isinstance(task, Task):
        task = parse_task(task)
    backend = reg.create("backend", task.backend, **task.backend_settings)
    try:
        backend.build_scene(task)
        backend.reset(int(seed))
        obs = backend.observe()
        cloud = CloudState.from_observation(obs, root_id=int(root_id),
                                            surface=getattr(task.object.start, "surface", None) or "table")
        yield SkillScene(task=task, backend=backend, observation=obs, cloud=cloud)
    finally:
        backend.close()


def pose_error_to_subgoal(T_o: np.ndarray, before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """Position (cm) and orientation (deg) error between where the object ended
    (``after``) and where the requested subgoal ``T_o`` would have put it from ``before``."""
    return pose_error(np.asarray(after, float), np.asarray(T_o, float) @ np.asarray(before, float))


# -------------------------------------------------------------------------------- trial


def failure_key(feasibility: Feasibility) -> str:
    """The name a rejected proposal is counted under: its failure mode's value."""
    return feasibility.mode.value if feasibility.mode else "infeasible"


@dataclass
class Check:
    """One proposal checked with FeasibleMotion."""

    index: int  #: position among the proposals (0-based)
    params: SkillParams
    feasibility: Feasibility
    seconds: float  #: time of the check


@dataclass
class Execution:
    """One feasible proposal executed in physics, and where the object went."""

    check: Check
    result: ExecutionResult  #: the skill's own report (its ``ok``, errors and contact)
    before: np.ndarray  #: object pose before the execution (world)
    after: np.ndarray  #: object pose after it
    seconds: float  #: time of the execution

    @property
    def params(self) -> SkillParams:
        return self.check.params

    @property
    def achieved(self) -> np.ndarray:
        """The transform the object really made: ``after @ inv(before)``."""
        return self.after @ invert(self.before)

    @property
    def error(self) -> tuple[float, float]:
        """Position (cm) and orientation (deg) error to the requested subgoal
        (:func:`pose_error_to_subgoal`)."""
        return pose_error_to_subgoal(self.params.T_o, self.before, self.after)

    def reached(self, cm: float = SUCCESS_CM, deg: float = SUCCESS_DEG) -> bool:
        """Whether the object ended within ``cm`` / ``deg`` of the requested subgoal."""
        e_cm, e_deg = self.error
        return bool(e_cm <= cm and e_deg <= deg)


@dataclass
class TrialResult:
    """What :func:`attempt` did: the proposals, every check in order and the executions."""

    requested: int  #: proposals asked for
    sampled: bool = False  #: the sampler's call returned
    proposals: list[SkillParams] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    executions: list[Execution] = field(default_factory=list)
    sample_seconds: float = 0.0  #: time of the sampler's call

    @property
    def missing(self) -> int:
        """Proposals the sampler did not return (asked for minus returned)."""
        return self.requested - len(self.proposals)

    @property
    def feasible(self) -> list[Check]:
        return [c for c in self.checks if c.feasibility.ok]

    @property
    def failures(self) -> dict[str, int]:
        """Rejected proposals by :func:`failure_key`, in the order first met."""
        out: dict[str, int] = {}
        for c in self.checks:
            if not c.feasibility.ok:
                key = failure_key(c.feasibility)
                out[key] = out.get(key, 0) + 1
        return out

    @property
    def check_seconds(self) -> float:
        return sum(c.seconds for c in self.checks)

    @property
    def executed(self) -> bool:
        return bool(self.executions)

    @property
    def execution(self) -> Execution | None:
        """The first execution (``None`` when no proposal was feasible)."""
        return self.executions[0] if self.executions else None


def attempt(skill: Skill, sampler: Sampler, cloud: CloudState, backend: Backend, context: SampleContext, n: int, *,
            executions: int = 1, check_all: bool = False, before_execution: Callable[[], None] | None = None,
            result: TrialResult | None = None) -> TrialResult:
    """One single-skill trial on the observed ``cloud``: ``sampler`` proposes ``n``
    parameter sets in one call (more than ``n`` are cut), they are checked in order with
    ``skill.feasible`` until ``executions`` feasible ones are found (every one with
    ``check_all``, as the skills benchmark measures the feasible rate), then those are
    executed in order, each after ``before_execution()`` when given (e.g. restoring a
    snapshot of the start), and the object pose is read before and after each.

    The result is filled in as the trial goes: a caller that passes its own ``result``
    still has what was done when a plugin raises."""
    result = TrialResult(requested=n) if result is None else result
    t = time.perf_counter()
    result.proposals = list(sampler.sample(cloud, skill, context, n))[:n]
    result.sample_seconds = time.perf_counter() - t
    result.sampled = True
    chosen: list[Check] = []
    for k, params in enumerate(result.proposals):
        if len(chosen) >= executions and not check_all:
            break
        t = time.perf_counter()
        feas = skill.feasible(params, cloud, backend)
        check = Check(index=k, params=params, feasibility=feas, seconds=time.perf_counter() - t)
        result.checks.append(check)
        if feas.ok and len(chosen) < executions:
            chosen.append(check)
    for check in chosen:
        if before_execution is not None:
            before_execution()
        before = backend.object_pose()
        t = time.perf_counter()
        res = skill.execute(check.params, cloud, backend, check.feasibility)
        seconds = time.perf_counter() - t
        result.executions.append(Execution(check=check, result=res, before=before, after=backend.object_pose(),
                                           seconds=seconds))
    return result
