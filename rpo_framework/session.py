"""Composition of one run: a task's plugins, observation, planning and execution.

:func:`open_session` turns a validated :class:`~rpo_framework.task.Task` into live plugin
instances (backend with its scene built, one :class:`~rpo_framework.planner.StepSpec` per
skeleton step); :meth:`Session.plan` observes and runs Algorithm 1; :meth:`Session.execute`
runs the plan in physics and measures the result against the goal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .errors import RpoError
from .geometry import invert, pose_error, to_pose7
from .interfaces import Backend, CloudState, ExecutionResult, Observation
from .planner import Plan, StepSpec, plan as run_planner
from .registry import Registry, get_registry
from .task import Task


@dataclass
class StepOutcome:
    step: int
    skill: str
    result: ExecutionResult
    image: np.ndarray | None = None


@dataclass
class RunReport:
    task: str
    seed: int
    plan: Plan | None
    observation: Observation | None
    start_pose: np.ndarray | None = None
    goal_pose: np.ndarray | None = None
    executed: list[StepOutcome] = field(default_factory=list)
    final_pose: np.ndarray | None = None
    pose_error_cm: float | None = None
    pose_error_deg: float | None = None
    success: bool = False
    images: dict[str, np.ndarray] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        stats = self.plan.stats.as_dict() if self.plan else {}
        return {
            "task": self.task,
            "seed": self.seed,
            "plan_found": bool(self.plan and self.plan.found),
            "success": bool(self.success),
            "planning_time_s": stats.get("planning_time_s"),
            "samples": stats.get("samples", 0),
            "failures": stats.get("failures", {}),
            "pose_error_cm": _round(self.pose_error_cm),
            "pose_error_deg": _round(self.pose_error_deg),
            "steps": [step_dict(s) for s in (self.plan.steps if self.plan else [])],
            "executed": [{"step": o.step, "skill": o.skill, "ok": o.result.ok, "error_cm": _round(o.result.error_cm),
                          "error_deg": _round(o.result.error_deg), "contact_kept": o.result.contact_kept,
                          "reason": o.result.reason} for o in self.executed],
            "stats": stats,
        }


def _round(v: float | None, n: int = 3) -> float | None:
    return None if v is None or not np.isfinite(v) else round(float(v), n)


def step_dict(step: Any) -> dict[str, Any]:
    return {
        "skill": step.skill,
        "subgoal": [round(float(x), 5) for x in to_pose7(step.params.T_o)],
        "contacts": {arm: [round(float(x), 5) for x in to_pose7(T)] for arm, T in step.params.T_pc.items()},
        "target_surface": step.params.target_surface,
    }


class Session:
    """Live plugins for one task on one backend."""

    def __init__(self, task: Task, registry: Registry, backend: Backend, steps: list[StepSpec], seed: int):
        self.task, self.registry, self.backend, self.steps, self.seed = task, registry, backend, steps, seed

    def observe_root(self) -> tuple[Observation, CloudState]:
        obs = self.backend.observe()
        start_surface = getattr(self.task.object.start, "surface", None)
        root = CloudState(points=obs.object_points, points_ds=obs.object_points_ds, T_from_root=np.eye(4),
                          root_id=0, surface=start_surface)
        return obs, root

    def plan(self, progress: Callable[[dict], None] | None = None) -> tuple[Plan, Observation, np.ndarray]:
        obs, root = self.observe_root()
        start = self.backend.object_pose()
        T_des = self.task.goal_pose(self.task.start_pose()) @ invert(start)
        p = self.task.planner
        result = run_planner(root, T_des, self.steps, self.backend, k_max=p.k_max, timeout_s=p.timeout_s,
                             rng=np.random.default_rng(self.seed), surfaces={s.name: s for s in self.task.surfaces},
                             surface_points=obs.surface_points, progress=progress)
        return result, obs, T_des

    def execute(self, plan: Plan, on_step: Callable[[StepOutcome], None] | None = None) -> list[StepOutcome]:
        outcomes = []
        for i, (step, spec) in enumerate(zip(plan.steps, self.steps)):
            res = spec.skill.execute(step.params, step.cloud_before, self.backend, step.feasibility)
            out = StepOutcome(step=i, skill=step.skill, result=res, image=self.backend.render())
            outcomes.append(out)
            if on_step:
                on_step(out)
            if not res.ok:
                break
        return outcomes

    def close(self) -> None:
        self.backend.close()


def open_session(task: Task, registry: Registry | None = None, seed: int | None = None) -> Session:
    """Instantiate the task's plugins and build its scene."""
    registry = registry or get_registry()
    from .task import check_plugins

    check_plugins(task, registry, source=task.name)
    seed = task.planner.seed if seed is None else seed
    backend = registry.create("backend", task.backend, **task.backend_settings)
    try:
        backend.build_scene(task)
        backend.reset(seed)
        steps = []
        for st in task.skeleton:
            skill = registry.create("skill", st.skill, **task.skill_settings.get(st.skill, {}))
            sname = task.samplers.for_skill(st.skill)
            sampler = registry.create("sampler", sname, **task.samplers.settings.get(sname, {}))
            choices = task.preconditions.get(st.skill)
            if choices is None:
                pres = [registry.create("precondition", n) for n in getattr(skill, "default_preconditions", ())]
            else:
                pres = [registry.create("precondition", c.name, **c.settings) for c in choices]
            steps.append(StepSpec(skill=skill, sampler=sampler, preconditions=pres, target_surface=st.target))
    except Exception:
        backend.close()
        raise
    return Session(task, registry, backend, steps, seed)


def run_task(task: Task, registry: Registry | None = None, seed: int | None = None, execute: bool = True,
             progress: Callable[[dict], None] | None = None,
             on_step: Callable[[StepOutcome], None] | None = None) -> RunReport:
    """Plan (and execute) a task; the report says whether the object reached the goal."""
    session = open_session(task, registry, seed)
    try:
        report = RunReport(task=task.name, seed=session.seed, plan=None, observation=None)
        report.images["before"] = session.backend.render()
        report.start_pose = session.backend.object_pose()
        report.goal_pose = task.goal_pose(task.start_pose())
        plan_result, obs, _ = session.plan(progress)
        report.plan, report.observation = plan_result, obs
        if plan_result.found and execute:
            report.executed = session.execute(plan_result, on_step)
            report.final_pose = session.backend.object_pose()
            cm, deg = pose_error(report.final_pose, report.goal_pose)
            report.pose_error_cm, report.pose_error_deg = cm, deg
            ex = task.execution
            report.success = (len(report.executed) == len(plan_result.steps) and all(o.result.ok for o in report.executed)
                              and cm <= ex.success_cm and deg <= ex.success_deg)
        return report
    finally:
        session.close()


def require(cond: bool, message: str) -> None:
    if not cond:
        raise RpoError(message)
