"""One single-skill trial scene: a task with one object on the table, observed once.

The set-up every single-skill experiment shares (``rpo datagen``'s attempts,
``benchmarks/skills.py``, ``rpo eval single-step``, ``benchmarks/sampler.py``): build the
task's scene in a fresh backend, reset it with a seed (camera noise, downsampling,
transit planning), observe the object, and hand out the root :class:`CloudState` and a
:class:`SampleContext` for step 0. :func:`pose_error_to_subgoal` measures an execution
against the *requested* subgoal, as the paper's single-step protocol does.

    with skill_scene(single_skill_task("pull_right", size, start), seed=3) as scene:
        proposals = sampler.sample(scene.cloud, skill, scene.context(rng), 15)
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np

from ..geometry import pose_error
from ..interfaces import Backend, CloudState, Observation, SampleContext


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

    def context(self, rng: np.random.Generator, target_surface: str | None = "table") -> SampleContext:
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
    from ..registry import get_registry
    from ..task import Task, parse_task

    reg = registry or get_registry()
    if not isinstance(task, Task):
        task = parse_task(task)
    backend = reg.create("backend", task.backend, **task.backend_settings)
    try:
        backend.build_scene(task)
        backend.reset(int(seed))
        obs = backend.observe()
        cloud = CloudState(points=obs.object_points, points_ds=obs.object_points_ds, T_from_root=np.eye(4),
                           root_id=int(root_id), surface=getattr(task.object.start, "surface", None) or "table")
        yield SkillScene(task=task, backend=backend, observation=obs, cloud=cloud)
    finally:
        backend.close()


def pose_error_to_subgoal(T_o: np.ndarray, before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """Position (cm) and orientation (deg) error between where the object ended
    (``after``) and where the requested subgoal ``T_o`` would have put it from ``before``."""
    return pose_error(np.asarray(after, float), np.asarray(T_o, float) @ np.asarray(before, float))
