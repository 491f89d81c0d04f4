"""The checks of a task that need more than its schema: the start and goal poses on their
surfaces (mesh files read), and every plugin it names, with its settings, against the
registry. :func:`rpo_framework.task.load_task` runs both (``rpo validate``); sessions
check plugins again when they compose one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import RpoError
from .scene import MeshShape

if TYPE_CHECKING:
    from .task import Task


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
