"""rpo's Python API: plan and execute long-horizon manipulation of rigid point-cloud objects.

::

    import rpo

    task = rpo.load_task("tasks/grasp_pull.yaml", overrides={"planner.timeout_s": 120})
    with rpo.plan(task, seed=0) as planned:      # build the scene, observe, plan
        print(planned.found, [s.skill for s in planned.plan.steps])
        report = rpo.execute(planned)            # execute in physics, measure the result
    print(report.success, report.pose_error_cm, report.pose_error_deg)

    report = rpo.run("tasks/grasp_pull.yaml", seed=0, out_dir="runs/gp")   # both, and the files

These are the functions and types the ``rpo`` command line itself uses (``rpo plan`` and
``rpo run`` are thin layers over :func:`run`). User errors raise :class:`RpoError`.
Reference: ``docs/api.md``.
"""

from rpo_framework import __version__
from rpo_framework.api import PlannedRun, execute, load_task, plan, registry, run, task_schema, write_outputs
from rpo_framework.errors import BackendUnavailable, RpoError
from rpo_framework.hookspecs import hookimpl
from rpo_framework.interfaces import ExecutionResult, SkillParams
from rpo_framework.planner import Plan, PlanStats, PlanStep
from rpo_framework.registry import Registry
from rpo_framework.session import RunReport, StepOutcome
from rpo_framework.task import Task

__all__ = [
    "__version__",
    # functions
    "load_task", "plan", "execute", "run", "registry", "task_schema", "write_outputs",
    # types
    "Task", "PlannedRun", "Plan", "PlanStep", "PlanStats", "SkillParams", "RunReport", "StepOutcome",
    "ExecutionResult", "Registry",
    # errors and plugin writing
    "RpoError", "BackendUnavailable", "hookimpl",
]
