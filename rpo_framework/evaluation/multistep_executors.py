"""Running the trials of ``rpo eval multistep``: in local processes or as Ray tasks (with
the robot's kinematics compiled first, :func:`warm_up`), the records back in the jobs'
order (:func:`run_multistep`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..errors import RpoError
from .multistep_records import job_key, trial_key
from .multistep_trials import MultistepJob, _base_record, run_trial
from .single_step import run_pool


def _run_local(jobs: Sequence[MultistepJob], workers: int, take: Callable[[dict[str, Any]], None]) -> None:
    run_pool(run_trial, jobs, workers, take)


_WARM: set[str] = set()


def warm_up(backend: str) -> None:
    """Compile the backend robot's kinematics once in this process, before any trial's
    planning clock runs: a Ray worker runs the code the driver shipped, whose compiled IK
    kernel (numba, cached next to the source) is not on disk yet, and its first IK call
    would otherwise spend seconds of the first trial's planning budget compiling."""
    if backend in _WARM:
        return
    from ..registry import get_registry
    from ..task import parse_task

    b = get_registry().create("backend", backend)
    try:
        b.build_scene(parse_task({"name": "warm-up", "skeleton": ["pull_right"], "goal": {"relative": {}},
                                  "object": {"shape": {"type": "cuboid", "size": [0.06, 0.06, 0.06]},
                                             "start": {"surface": "table", "xy": [0.35, 0.0]}}}))
        robot = b.robot
        q = np.asarray(robot.home(), float)
        q_arms = {arm: q[robot.arm_slice(arm)] for arm in ("left", "right")}
        tips = {arm: robot.fk(arm, q_arm) for arm, q_arm in q_arms.items()}
        for arm, q_arm in q_arms.items():
            robot.ik(arm, tips[arm], q_arm)
            robot.jacobian(arm, q_arm)
        robot.ik_local(tips, q_arms)
    finally:
        b.close()
    _WARM.add(backend)


def _ray_trial(plugin_modules: list, job: MultistepJob) -> dict[str, Any]:
    """A Ray task: one trial on a worker (the driver's plugins registered first, the
    robot's kinematics compiled before the trial: :func:`warm_up`)."""
    from ..datagen.generate import _register_plugins

    _register_plugins(plugin_modules)
    warm_up(job.backend)
    return run_trial(job)


def _run_ray(jobs: Sequence[MultistepJob], address: str | None, workers: int,
             take: Callable[[dict[str, Any]], None]) -> None:
    """The trials as Ray tasks on the cluster at ``address`` (default: a local Ray
    instance with ``workers`` CPUs), shipped as ``rpo datagen --executor ray`` ships its
    shards (:func:`~rpo_framework.datagen.generate.ray_runtime_env`: this installation's
    packages and the driver's plugin list). The workers read the learned samplers'
    models from the driver's models folder (``RPO_MODELS_DIR`` is set to it for them): on
    a cluster it must be at that path on every node (a shared file system), or set
    ``RPO_MODELS_DIR`` before starting the run. A trial whose worker dies (after Ray's
    retries) is recorded as crashed, with Ray's reason."""
    import tempfile

    try:
        import ray
    except ImportError:
        raise RpoError("--executor ray needs Ray: pip install 'rpo[ray]'") from None
    from ..datagen.generate import (RAY_RETRIES, RAY_RETRY_EXCEPTIONS, _failure_reason, cancel_ray_tasks,
                                    ray_plugin_modules, ray_runtime_env)
    from ..learning import MODELS_ENV, default_models_dir

    plugins = ray_plugin_modules()
    started = False
    with tempfile.TemporaryDirectory(prefix="rpo-ray-ship-") as stage:
        if not ray.is_initialized():
            env = ray_runtime_env(plugins, Path(stage))
            env["env_vars"] = {MODELS_ENV: str(default_models_dir().resolve())}
            kwargs: dict[str, Any] = {"num_cpus": max(1, workers)} if address is None else {}
            try:
                ray.init(address=address, runtime_env=env, log_to_driver=False, **kwargs)
            except (ConnectionError, ValueError, RuntimeError, ray.exceptions.RayError) as exc:
                raise RpoError(f"could not connect to Ray{f' at {address}' if address else ''}: {exc}") from None
            started = True
        task = ray.remote(max_retries=RAY_RETRIES, retry_exceptions=list(RAY_RETRY_EXCEPTIONS))(_ray_trial)
        refs = {task.options(name=f"rpo-multistep-{j.shape}-{j.skeleton}-{j.seed}").remote(plugins, j): j for j in jobs}
        try:
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1)
                for r in ready:
                    job = refs.pop(r)
                    try:
                        rec = ray.get(r)
                    except ray.exceptions.RayError as exc:
                        rec = _base_record(job)
                        rec["error"] = f"ray: {_failure_reason(exc)}"
                    take(rec)
        except BaseException:  # Ctrl-C, SIGTERM, a fatal trial: the cluster stops working on this run
            cancel_ray_tasks(refs)
            raise
        finally:
            if started:
                ray.shutdown()


def run_multistep(jobs: Sequence[MultistepJob], *, workers: int = 2, executor: str = "local",
                  address: str | None = None, on_trial: Callable[[dict[str, Any], int, int], None] | None = None
                  ) -> list[dict[str, Any]]:
    """Run ``jobs``; records sorted by (shape, skeleton, seed, sampler) in the jobs' order.
    ``on_trial(record, done, total)`` is called as trials finish. The first
    :class:`RpoError` a trial meets stops the run and is raised."""
    if executor not in ("local", "ray"):
        raise RpoError(f"--executor must be local or ray, not {executor!r}")
    if int(workers) < 1:
        raise RpoError(f"--workers must be at least 1, got {workers}")
    order = {j.index: j for j in jobs}
    records: list[dict[str, Any]] = []

    def take(rec: dict[str, Any]) -> None:
        if "fatal" in rec:
            raise RpoError(f"sampler {rec['sampler']!r} on {rec['shape']} {rec['skeleton']} (seed {rec['seed']}): "
                           f"{rec['fatal']}")
        records.append(rec)
        if on_trial:
            on_trial(rec, len(records), len(order))

    if executor == "ray":
        _run_ray(jobs, address, workers, take)
    else:
        _run_local(jobs, workers, take)
    rank = {job_key(j): j.index for j in jobs}
    records.sort(key=lambda r: rank.get(trial_key(r), 0))
    return records
