"""The Python API: load a task, plan it, execute the plan, write the run's files.

Re-exported by the top-level package :mod:`rpo` (``import rpo``) and used by the CLI's
``rpo plan`` / ``rpo run``, which are thin layers over :func:`run`. See ``docs/api.md``.

Errors a user can cause (a bad task file, a bad override, an unknown plugin, a seed out of
range, ``gui=True`` without a display) raise :class:`~rpo_framework.errors.RpoError` with
one clear message, as the CLI prints them.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Union

from .errors import RpoError
from .planner import Plan
from .registry import Registry, get_registry
from .session import RunReport, Session, StepOutcome, execute_run, open_session, plan_run
from .task import Task, task_schema  # noqa: F401  (task_schema is part of the API)
from .task import load_task as _load_task

TaskLike = Union[Task, str, os.PathLike]
Overrides = Union[Mapping[str, Any], Iterable[str], None]
ProgressFn = Callable[[dict], None]
StepFn = Callable[[StepOutcome], None]


def registry() -> Registry:
    """The process-wide plugin registry (backends, skills, samplers, preconditions found
    through the ``rpo`` entry points), the one ``rpo plugins`` lists."""
    return get_registry()


def load_task(path: str | os.PathLike[str], overrides: Overrides = None, *, registry: Registry | None = None) -> Task:
    """Read and validate a task file, as ``rpo validate`` does.

    ``overrides`` change values before validation, like ``--set``: a mapping of dotted
    keys to values (``{"planner.timeout_s": 60, "skeleton.0": "pull_left"}``, values used
    as given) or a list of ``"dotted.key=value"`` strings (values parsed as YAML). Plugin
    names are checked against ``registry`` (default: :func:`registry`). Raises
    :class:`RpoError` listing every problem.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise RpoError(f"load_task: expected the path of a task file, got {type(path).__name__}")
    if overrides is None:
        overrides = ()
    elif isinstance(overrides, (str, bytes)):
        raise RpoError("load_task: overrides must be a mapping of dotted keys to values or a list of "
                       f"'dotted.key=value' strings, not one string ({overrides!r})")
    elif not isinstance(overrides, Mapping):
        overrides = list(overrides)
        bad = [o for o in overrides if not isinstance(o, str)]
        if bad:
            raise RpoError(f"load_task: each override must be a 'dotted.key=value' string, got {bad[0]!r}")
    return _load_task(path, overrides, registry=registry or get_registry())


class PlannedRun:
    """What :func:`plan` returns: the plan and the simulation it was made in, still open
    (the scene as it was observed), ready for :func:`execute`.

    ``plan`` is the planner's :class:`~rpo_framework.planner.Plan` (``found``, ``steps``,
    ``stats``, ``reason``), ``report`` the :class:`~rpo_framework.session.RunReport` so far
    (nothing executed). Executing or :meth:`close` releases the simulator; so does leaving a
    ``with`` block.
    """

    def __init__(self, session: Session, report: RunReport, started: float | None = None):
        self._session: Session | None = session
        self.task: Task = session.task
        self.report = report
        self._started = time.perf_counter() if started is None else started  # for report.wall_s

    @property
    def plan(self) -> Plan:
        return self.report.plan

    @property
    def found(self) -> bool:
        """Whether a plan reaching the goal was found."""
        return bool(self.report.plan and self.report.plan.found)

    @property
    def seed(self) -> int:
        return self.report.seed

    @property
    def closed(self) -> bool:
        """Whether the simulator is released (after :func:`execute` or :meth:`close`)."""
        return self._session is None

    def as_dict(self) -> dict[str, Any]:
        """The plan as ``rpo plan --json`` prints it (without ``out``)."""
        return self.report.as_dict()

    def close(self) -> None:
        """Release the simulator without executing (idempotent)."""
        if self._session is not None:
            session, self._session = self._session, None
            session.close()

    def __enter__(self) -> "PlannedRun":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self.closed else "open"
        return f"<PlannedRun {self.task.name!r} seed {self.seed}: {'found' if self.found else 'no plan'}, {state}>"


def check_seed(seed: Any, what: str = "seed") -> None:
    """A planner seed is ``None`` (the task's) or an integer in [0, 2**63)."""
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63):
        raise RpoError(f"{what} must be a non-negative integer below 2**63, got {seed!r}")


def _as_task(task: TaskLike, reg: Registry, gui: bool) -> Task:
    if isinstance(task, (str, os.PathLike)):
        task = load_task(task, registry=reg)
    elif not isinstance(task, Task):
        raise RpoError(f"expected a Task (rpo.load_task) or the path of a task file, got {type(task).__name__}")
    if gui:  # the backend opens its viewer (pybullet GUI, SAPIEN viewer); the caller's task is not changed
        task = task.model_copy(update={"backend_settings": {**task.backend_settings, "gui": True}})
    return task


def plan(task: TaskLike, seed: int | None = None, *, gui: bool = False, registry: Registry | None = None,
         progress: ProgressFn | None = None, cloud: Any = None, cloud_frame: Any = None) -> PlannedRun:
    """Build the task's scene, observe it and plan (the paper's Algorithm 1), as ``rpo
    plan`` does.

    ``task``: a :class:`Task` or the path of a task file. ``seed``: the planner seed
    (default: the task's ``planner.seed``). ``gui``: open the backend's viewer (refused at
    once, with an :class:`RpoError`, where no display is found). ``progress`` is called
    with ``{"pass", "step", "samples", "buffers", "elapsed_s"}`` while planning. Returns a
    :class:`PlannedRun` whose simulator stays open for :func:`execute`.

    ``cloud`` (``rpo plan --cloud``, see ``docs/clouds.md``): plan for the object seen in
    this point cloud instead of the simulated one: the path of a ``.ply`` / ``.pcd`` /
    ``.npy`` file or an (N, 3) array of points, in metres, in the world frame or in the
    frame that ``cloud_frame`` maps to it (16 or 7 numbers, or a file, as
    ``--cloud-frame``). A bad cloud is an :class:`RpoError` before any scene is built.
    :func:`execute` then runs the plan in the task's own scene, with its true object.
    """
    t0 = time.perf_counter()
    check_seed(seed)
    reg = registry or get_registry()
    task = _as_task(task, reg, gui)
    if cloud is None:
        if cloud_frame is not None:
            raise RpoError("cloud_frame needs a cloud")
        session = open_session(task, reg, seed)
    else:
        from .cloud import as_cloud_object, open_cloud_session

        session = open_cloud_session(task, as_cloud_object(task, cloud, cloud_frame), reg, seed)
    try:
        report = plan_run(session, progress)
        if cloud is not None:
            report.cloud = session.cloud.summary()
    except BaseException:
        session.close()
        raise
    return PlannedRun(session, report, started=t0)


def execute(planned: PlannedRun, *, out_dir: str | os.PathLike[str] | None = None, on_step: StepFn | None = None,
            progress: ProgressFn | None = None, video: bool | None = None) -> RunReport:
    """Execute a :class:`PlannedRun` in physics, in the scene it was planned in, measure
    the final pose against the goal and release the simulator.

    When no plan was found nothing is executed (``success`` is false). ``on_step`` is
    called with each executed step's :class:`StepOutcome`; ``progress`` as in :func:`plan`
    while replanning. With ``out_dir`` the run's files are written there (see :func:`run`).
    Returns the :class:`RunReport`. A :class:`PlannedRun` executes once. The execution's
    joint trajectories are recorded (``report.recording``, written to ``plan.json``) and,
    with ``video`` (default: the task's ``execution.video.enabled``), filmed into
    ``execution.mp4`` (or ``.gif``; docs/run-outputs.md).
    """
    if not isinstance(planned, PlannedRun):
        raise RpoError(f"execute: expected what rpo.plan returns, got {type(planned).__name__}")
    check_out_dir(out_dir)
    if video is None or video:
        from .video import check_format

        check_format(planned.task.execution.video.format)
    session = planned._session
    if session is None:
        raise RpoError(f"execute: this plan of {planned.task.name!r} was already executed or closed; plan again")
    try:
        if planned.found and hasattr(session, "execution_session"):  # planned for a cloud: the true object's scene
            session = planned._session = session.execution_session(planned.report)
        report = execute_run(session, planned.report, on_step, progress, video=video)
        report.wall_s = time.perf_counter() - planned._started
    finally:
        planned.close()
    if out_dir is not None:
        write_outputs(report, out_dir)
    return report


_execute = execute  # run() has an argument of that name


def run(task: TaskLike, seed: int | None = None, *, out_dir: str | os.PathLike[str] | None = None,
        execute: bool = True, gui: bool = False, registry: Registry | None = None,
        progress: ProgressFn | None = None, on_step: StepFn | None = None, cloud: Any = None,
        cloud_frame: Any = None, video: bool | None = None) -> RunReport:
    """Plan and execute a task, as ``rpo run`` does (``execute=False``: plan only, as
    ``rpo plan``), and return the :class:`RunReport` (``success``, ``pose_error_cm`` /
    ``_deg``, ``plan``, ``executed``, ``as_dict()``).

    Arguments as in :func:`plan` (``cloud``, ``cloud_frame``: plan for a user's cloud) and
    :func:`execute`. With ``out_dir``, ``plan.json``,
    ``stats.json`` and the pictures are written there (the CLI passes
    ``runs/<task>-<time>/`` unless ``--out`` is given); without it nothing is written.
    """
    check_out_dir(out_dir)
    if execute and (video is None or video) and not isinstance(task, (str, os.PathLike)):
        from .video import check_format

        check_format(task.execution.video.format)  # before anything is planned
    planned = plan(task, seed, gui=gui, registry=registry, progress=progress, cloud=cloud, cloud_frame=cloud_frame)
    if execute:
        return _execute(planned, out_dir=out_dir, on_step=on_step, progress=progress, video=video)
    planned.report.wall_s = time.perf_counter() - planned._started
    planned.close()
    if out_dir is not None:
        write_outputs(planned.report, out_dir)
    return planned.report


def write_outputs(report: RunReport, out_dir: str | os.PathLike[str]) -> Path:
    """Write a report's files into ``out_dir`` (created if needed): ``plan.json``,
    ``stats.json``, ``scene_0_before.png``, one ``scene_<k>_after_<skill>.png`` per
    executed step and one ``plan_<k>_<skill>.png`` per planned step, ``task.yaml`` and
    ``plan.glb``; after an execution also the joint trajectories (in ``plan.json``) and the
    video (``docs/run-outputs.md``). Returns the folder."""
    from .report import write_outputs as _write

    check_out_dir(out_dir)
    out = Path(out_dir)
    try:
        _write(report, out)
    except OSError as exc:
        raise RpoError(f"cannot write the run's files to {out}/: {exc.strerror or exc}") from None
    return out


def check_out_dir(out_dir: Any) -> None:
    """An output folder that cannot be one fails before anything is planned (``None``: none)."""
    if out_dir is None:
        return
    if not isinstance(out_dir, (str, os.PathLike)):
        raise RpoError(f"out_dir: expected a folder path, got {type(out_dir).__name__}")
    if Path(out_dir).exists() and not Path(out_dir).is_dir():
        raise RpoError(f"output folder {out_dir} is a file, not a folder")
