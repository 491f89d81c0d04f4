"""``rpo eval multistep``: the paper's multi-step protocol (Table 1) and its variants.

Protocol (paper, "Multi-Step Planning", Table 1; appendix tables of noisy clouds, failure
modes and samples): for each skeleton (P->G, G->P, P->G->P) and object shape, ``trials``
random problems with seeds ``seed, seed + 1, ...`` (:func:`~rpo_framework.evaluation.
problems.random_problem`: a random object, a random stable start pose and a random stable
goal pose). Each sampler plans every problem (the same problems for every sampler) with
the planning budget, the plan is executed in physics (re-observing and replanning as the
task schema's ``execution`` defaults say) and measured against the goal. Per trial:

* **plan found** within the budget: the paper's Table 1 "success rate" (planning success);
* **success** after execution: the object within 3 cm / 20 deg of the goal (of a pose
  equivalent to it under the object's symmetries);
* planning time, samples drawn, rejected samples by failure mode, per skeleton step too
  (from the planner's progress reports), where the execution failed and why.

Each trial is planned, executed and measured in a fresh scene with fresh plugin instances
and seeded from its problem's seed alone (``run_task(task, seed)``), so its result does
not depend on the number of workers, the executor, the order the trials finish or the
other samplers in the run. Only the wall-clock budget ties a trial to the machine: a
search that would end near the budget may end on either side of it on a loaded machine,
and a search that times out has drawn as many samples as the time allowed.

Outputs (``--out``, default ``runs/multistep-<time>/``): ``trials.csv`` and
``trials.json`` (one record per trial, :data:`CSV_FIELDS`), ``summary.json`` (the
protocol, the command line, one row per shape, noise, skeleton and sampler: see
:func:`summarise`) and, while the run goes on, ``trials.jsonl`` (each record as it comes:
an interrupted run leaves what it did). ``rpo eval report`` reads these folders.
"""

from __future__ import annotations

import csv
import json
import math
import shlex
import statistics
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..errors import RpoError
from ..trial import SUCCESS_CM, SUCCESS_DEG
from .problems import SHAPES, SKELETONS, SKIPPED, is_flip, random_problem, shape_ranges, skeleton_skills
from .single_step import SamplerSpec, _jsonable, _split_list, resolve_samplers, run_pool
from .stats import mean_ci, wilson_interval

#: Defaults of the protocol (the paper: 200 problems per skeleton, a 5 minute budget).
TRIALS, FIRST_SEED, BUDGET_S = 30, 1000, 60.0
#: Failure modes of the planner (``FailureMode`` values), in table order.
MODES = ("precondition", "colliding_start", "colliding_goal", "infeasible_path", "no_sample")
#: What became of a trial.
OUTCOMES = ("success", "no_plan", "step_missed", "off_goal", "crashed")

#: Per-trial CSV columns, in order (JSON-encoded where a value is a list or a mapping).
CSV_FIELDS = ["shape", "skeleton", "skills", "sampler", "sampler_name", "settings", "seed", "noise", "flip",
              "object", "budget_s", "backend", "plan_found", "success", "outcome", "failed_step", "failed_skill", "exec_reason",
              "planning_time_s", "samples", "samples_per_step", "failures", "failures_by_step", "pose_error_cm",
              "pose_error_deg", "steps_executed", "contact_lost", "replans", "wall_s", "error"]
#: Columns that measure time, not outcome (they differ between otherwise identical runs).
TIMING_FIELDS = ("planning_time_s", "wall_s")
#: The fields that name a trial: results merged from several runs keep one record per key.
KEY_FIELDS = ("shape", "skeleton", "sampler", "seed", "noise")
#: The depth-noise parameters of ``--noise`` (the task schema's ``perception.noise``).
NOISE_KEYS = ("axial_base", "axial_quadratic", "lateral_px", "quantization")


def trial_key(rec: dict[str, Any]) -> tuple:
    """``(shape, skeleton, sampler, seed, noise)`` of a trial record."""
    return (str(rec["shape"]), str(rec["skeleton"]), str(rec["sampler"]), int(rec["seed"]), bool(rec["noise"]))


# ------------------------------------------------------------------------------- options

def parse_skeletons(values: Iterable[str] | None) -> list[str]:
    """``PG,GP,PGP`` (comma-separated or repeated; ``P->G`` and lower case accepted)."""
    out = []
    for v in _split_list(values) or list(SKELETONS):
        s = v.upper().replace("->", "").replace("→", "").replace(" ", "")
        if s not in SKELETONS:
            raise RpoError(f"unknown skeleton {v!r}; choose from {', '.join(SKELETONS)}")
        if s not in out:
            out.append(s)
    return out


def parse_shapes(values: Iterable[str] | None) -> list[str]:
    out = []
    for v in _split_list(values) or ["cuboid"]:
        s = v.lower()
        if s not in SHAPES:
            raise RpoError(f"unknown shape {v!r}; choose from {', '.join(SHAPES)}")
        if s not in out:
            out.append(s)
    return out


def parse_ranges(items: Iterable[str] | None, shapes: Sequence[str]) -> dict[str, dict[str, list[float]]]:
    """``--range SHAPE.PARAM=LOW:HIGH`` (repeatable) over :data:`~rpo_framework.evaluation.
    problems.SHAPE_RANGES`: the resolved ranges of every shape in ``shapes``."""
    over: dict[str, dict[str, tuple[float, float]]] = {s: {} for s in SHAPES}
    for item in items or ():
        key, eq, value = str(item).partition("=")
        shape, dot, param = key.strip().partition(".")
        if not eq or not dot or not param:
            raise RpoError(f"--range {item!r}: expected SHAPE.PARAM=LOW:HIGH, e.g. cylinder.radius=0.02:0.04")
        if shape not in SHAPES:
            raise RpoError(f"--range {item!r}: unknown shape {shape!r}; choose from {', '.join(SHAPES)}")
        parts = value.replace(",", ":").split(":")
        try:
            lo, hi = (float(p) for p in parts)
        except ValueError:
            raise RpoError(f"--range {item!r}: expected two numbers LOW:HIGH (metres; ratios for the bottle's neck)") from None
        over[shape][param.strip()] = (lo, hi)
    out = {}
    for shape in SHAPES:
        try:
            rg = shape_ranges(shape, over[shape])
        except ValueError as exc:
            raise RpoError(f"--range: {exc}") from None
        if shape in shapes:
            out[shape] = {k: [float(a), float(b)] for k, (a, b) in rg.items()}
    return out


def noise_settings(enabled: bool, items: Iterable[str] | None = ()) -> dict[str, Any] | None:
    """The ``perception.noise`` of the run's tasks: ``None`` (off), or the task schema's
    noise model with its defaults and the ``KEY=VALUE`` overrides (any implies on),
    checked by the schema and returned in full (every parameter)."""
    from pydantic import ValidationError

    from ..task_settings import NoiseSettings
    from ..yaml_input import apply_overrides

    items = list(items or ())
    if not enabled and not items:
        return None
    raw = apply_overrides({}, items)
    unknown = sorted(set(raw) - set(NOISE_KEYS))
    if unknown:
        raise RpoError(f"--noise-set: unknown noise parameters {unknown}; known: {', '.join(NOISE_KEYS)}")
    try:
        ns = NoiseSettings(**{**raw, "enabled": True})
    except ValidationError as exc:
        raise RpoError("--noise-set: " + "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())) from None
    return ns.model_dump()


# ------------------------------------------------------------------------------- trials

@dataclass
class MultistepJob:
    index: int
    shape: str
    skeleton: str
    seed: int
    spec: SamplerSpec
    budget_s: float = BUDGET_S
    backend: str = "pybullet"
    noise: dict[str, Any] | None = None
    ranges: dict[str, Any] = field(default_factory=dict)


class StepFailures:
    """The planner's progress callback that attributes rejected samples to skeleton steps.

    The planner reports after every step of every pass that had nodes to expand, with
    the counts so far (``failures``) and the buffer sizes; what changed since the last
    report happened in that step. What happens after the last report belongs to the step
    that ends the search: the last one when a plan is found, else the next step with
    nodes after the last reported one (see :meth:`finish`). Progress reports of a replan
    during execution (a new search: pass 1, step 0 again) are not counted."""

    def __init__(self, n_steps: int):
        self.n = n_steps
        self.by_step = [Counter() for _ in range(n_steps)]
        self.last: Counter = Counter()
        self.last_step: int | None = None
        self.buffers: list[int] | None = None
        self.frozen = False

    def __call__(self, info: dict[str, Any]) -> None:
        if self.frozen:
            return
        if self.last_step is not None and info.get("pass") == 1 and info.get("step") == 0:
            self.frozen = True  # a replan's search
            return
        now = Counter({str(getattr(k, "value", k)): int(v) for k, v in (info.get("failures") or {}).items()})
        t = int(info["step"])
        self.by_step[t].update(now - self.last)
        self.last, self.last_step, self.buffers = now, t, list(info.get("buffers") or [])

    def finish(self, total: dict[str, int], found: bool) -> list[dict[str, int]]:
        """Per step ``{mode: count}``; ``total`` is the search's final ``failures``."""
        rest = Counter({k: int(v) for k, v in total.items() if v}) - self.last
        if sum(rest.values()):
            if found or self.last_step is None:
                t = self.n - 1 if found else 0
            else:
                t = next((s for s in range(self.last_step + 1, self.n) if self.buffers and self.buffers[s] > 0), 0)
            self.by_step[t].update(rest)
        return [{m: int(c[m]) for m in MODES if c[m]} for c in self.by_step]


def _base_record(job: MultistepJob) -> dict[str, Any]:
    spec = job.spec
    return {"shape": job.shape, "skeleton": job.skeleton, "skills": [], "sampler": spec.label,
            "sampler_name": spec.sampler, "settings": dict(spec.settings), "seed": int(job.seed),
            "noise": job.noise is not None, "flip": False, "object": {}, "budget_s": float(job.budget_s),
            "backend": job.backend, "plan_found": False, "success": False, "outcome": "crashed", "failed_step": None,
            "failed_skill": "",
            "exec_reason": "", "planning_time_s": None, "samples": 0, "samples_per_step": [], "failures": {},
            "failures_by_step": [], "pose_error_cm": None, "pose_error_deg": None, "steps_executed": 0,
            "contact_lost": False, "replans": 0, "wall_s": 0.0, "error": ""}


def run_trial(job: MultistepJob) -> dict[str, Any]:
    """Plan, execute and measure one problem with one sampler, in a fresh scene; returns
    its record (:data:`CSV_FIELDS`). An :class:`RpoError` (e.g. a learned sampler without
    a trained model for a skill) is returned under ``"fatal"``; any other exception
    under ``"error"`` (the trial counts as a failure, outcome ``crashed``)."""
    from ..session import run_task
    from ..task import parse_task

    t0 = time.perf_counter()
    rec = _base_record(job)
    try:
        problem = random_problem(job.skeleton, job.seed, job.shape, job.ranges.get(job.shape))
        rec["skills"] = list(problem.skills or SKELETONS[job.skeleton])
        rec["flip"] = is_flip(problem)
        rec["object"] = dict(problem.shape or {"type": "cuboid", "size": problem.size})
        task = parse_task(problem.task_dict(job.spec.sampler, job.budget_s, job.backend, job.spec.settings,
                                            noise=job.noise or False), source=f"problem {job.shape} {job.skeleton} {job.seed}")
        tracker = StepFailures(len(rec["skills"]))
        report = run_task(task, seed=job.seed, progress=tracker, video=False)  # nothing is written: no video
        d = report.as_dict()
        stats = d.get("stats") or {}
        rec.update(plan_found=d["plan_found"], success=d["success"], planning_time_s=d["planning_time_s"],
                   samples=int(d["samples"] or 0), samples_per_step=list(stats.get("samples_per_step") or []),
                   failures={m: int(v) for m, v in (d["failures"] or {}).items() if v},
                   pose_error_cm=d["pose_error_cm"], pose_error_deg=d["pose_error_deg"],
                   steps_executed=len(d["executed"]), replans=len(d["replans"] or []),
                   contact_lost=any(not e["contact_kept"] for e in d["executed"]))
        rec["failures_by_step"] = tracker.finish(d["failures"] or {}, d["plan_found"])
        missed = next((e for e in d["executed"] if not e["ok"]), None)
        if missed is not None:
            rec["failed_step"], rec["failed_skill"] = int(missed["step"]), missed["skill"]
            rec["exec_reason"] = missed["reason"] or (f"missed its subgoal by {missed['error_cm']} cm / "
                                                      f"{missed['error_deg']} deg")
        if d["success"]:
            rec["outcome"] = "success"
        elif not d["plan_found"]:
            rec["outcome"] = "no_plan"
        elif missed is not None:
            rec["outcome"] = "step_missed"
        else:
            rec["outcome"] = "off_goal"
            rec["exec_reason"] = f"ended {d['pose_error_cm']} cm / {d['pose_error_deg']} deg off the goal"
    except RpoError as exc:
        rec["fatal"] = str(exc)
    except Exception as exc:  # a crashed trial is a failed trial, with its reason kept
        rec.update(error=f"{type(exc).__name__}: {exc}", outcome="crashed", plan_found=False, success=False)
    rec["wall_s"] = round(time.perf_counter() - t0, 3)
    return rec


def make_jobs(shapes: Sequence[str], skeletons: Sequence[str], specs: Sequence[SamplerSpec], *, trials: int,
              seed: int, budget_s: float, backend: str, noise: dict[str, Any] | None,
              ranges: dict[str, Any]) -> tuple[list[MultistepJob], list[dict[str, str]]]:
    """The run's trials, seed-major (every shape, skeleton and sampler meets its first
    problem early: a sampler that cannot run at all stops the run at once), and the
    (shape, skeleton) pairs left out (:data:`~rpo_framework.evaluation.problems.SKIPPED`)."""
    pairs, skipped = [], []
    for shape in shapes:
        for sk in skeletons:
            if (shape, sk) in SKIPPED:
                skipped.append({"shape": shape, "skeleton": sk, "reason": SKIPPED[shape, sk]})
            else:
                pairs.append((shape, sk))
    jobs = [MultistepJob(index=0, shape=shape, skeleton=sk, seed=seed + i, spec=spec, budget_s=budget_s,
                         backend=backend, noise=noise, ranges=ranges)
            for i in range(trials) for shape, sk in pairs for spec in specs]
    for k, j in enumerate(jobs):
        j.index = k
    return jobs, skipped


# ---------------------------------------------------------------------------- executors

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
    rank = {(j.shape, j.skeleton, j.seed, j.spec.label): j.index for j in jobs}
    records.sort(key=lambda r: rank.get((r["shape"], r["skeleton"], r["seed"], r["sampler"]), 0))
    return records


# ------------------------------------------------------------------------------ summary

def _group_order(records: Sequence[dict[str, Any]]) -> list[tuple]:
    samplers = list(dict.fromkeys(str(r["sampler"]) for r in records))
    keys = {(r["shape"], bool(r["noise"]), r["skeleton"], str(r["sampler"])) for r in records}

    def rank(k):
        shape, noise, sk, s = k
        return (SHAPES.index(shape) if shape in SHAPES else 99, noise,
                list(SKELETONS).index(sk) if sk in SKELETONS else 99, samplers.index(s))

    return sorted(keys, key=rank)


def _step_samples(rs: Sequence[dict[str, Any]], t: int) -> int:
    return int(sum(int(r["samples_per_step"][t]) for r in rs if len(r["samples_per_step"] or []) > t))


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


def _finite(values: Iterable[Any]) -> list[float]:
    out = []
    for v in values:
        try:
            f = float(v)
        except (TypeError, ValueError):
            continue
        if math.isfinite(f):
            out.append(f)
    return out


def _mean_half(values: Iterable[Any]) -> dict[str, float | None]:
    vals = _finite(values)
    m, h = mean_ci(vals)
    return {"mean": m if vals else None, "ci95_half": h if len(vals) > 1 else None,
            "median": statistics.median(vals) if vals else None, "n": len(vals)}


def _counts(rs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    n = len(rs)
    ok = sum(bool(r["success"]) for r in rs)
    found = sum(bool(r["plan_found"]) for r in rs)
    return {"trials": n, "successes": ok, "success_rate": _rate(ok, n), "success_ci95": list(wilson_interval(ok, n)),
            "plans_found": found, "plan_found_rate": _rate(found, n), "plan_found_ci95": list(wilson_interval(found, n))}


def summarise(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (shape, noise, skeleton, sampler): trials; success after execution and
    plan found within the budget, each with its 95% Wilson interval; planning time over
    found plans (median, mean with its 95% t half-width); samples per found plan, per
    failed search and over all; final pose error over successes; rejected samples by
    failure mode (totals, and the share of trials in which each occurred, as the paper's
    failure table counts them), by skeleton step; outcomes; the execution failures by
    skill; flips (goals on the opposite face) and the other problems counted apart;
    budgets and backends of the trials; crashed trials."""
    rows = []
    for shape, noise, sk, sampler in _group_order(records):
        rs = [r for r in records if r["shape"] == shape and bool(r["noise"]) == noise and r["skeleton"] == sk
              and str(r["sampler"]) == sampler]
        found = [r for r in rs if r["plan_found"]]
        ok = [r for r in rs if r["success"]]
        modes: Counter = Counter()
        modes_trials: Counter = Counter()
        skills = list(rs[0]["skills"]) if rs else []
        by_step = [Counter() for _ in skills]
        for r in rs:
            f = {k: int(v) for k, v in (r["failures"] or {}).items() if v}
            modes.update(f)
            modes_trials.update(set(f))
            for t, c in enumerate(r["failures_by_step"] or []):
                if t < len(by_step):
                    by_step[t].update({k: int(v) for k, v in c.items()})
        outcomes = Counter(r["outcome"] for r in rs)
        missed = Counter(r["failed_skill"] for r in rs if r["outcome"] == "step_missed" and r["failed_skill"])
        missed_step = Counter(int(r["failed_step"]) for r in rs if r["outcome"] == "step_missed"
                              and r.get("failed_step") is not None)
        flips = [r for r in rs if r["flip"]]
        plain = [r for r in rs if not r["flip"]]
        rows.append({
            "shape": shape, "noise": noise, "skeleton": sk, "skills": skills, "sampler": sampler,
            "sampler_name": rs[0]["sampler_name"], "settings": rs[0]["settings"],
            **_counts(rs),
            "planning_time_s": _mean_half(r["planning_time_s"] for r in found),
            "samples_per_found_plan": _mean_half(r["samples"] for r in found),
            "samples_per_failed_search": _mean_half(r["samples"] for r in rs if not r["plan_found"]),
            "samples_all": _mean_half(r["samples"] for r in rs),
            "pose_error_cm": _mean_half(r["pose_error_cm"] for r in ok),
            "pose_error_deg": _mean_half(r["pose_error_deg"] for r in ok),
            "failures": {m: int(modes[m]) for m in MODES if modes[m]},
            "failure_trials_rate": {m: modes_trials[m] / len(rs) for m in MODES if modes_trials[m]},
            "failures_by_step": [{"step": t, "skill": skills[t], "samples": _step_samples(rs, t),
                                  "missed_in_execution": int(missed_step[t]), **{m: int(c[m]) for m in MODES if c[m]}}
                                 for t, c in enumerate(by_step)],
            "outcomes": {o: int(outcomes[o]) for o in OUTCOMES if outcomes[o]},
            "missed_by_skill": dict(sorted(missed.items())),
            "contact_lost": sum(bool(r.get("contact_lost")) for r in rs),
            "contact_lost_failed": sum(bool(r.get("contact_lost")) for r in rs if not r["success"]),
            "flip": _counts(flips), "no_flip": _counts(plain),
            "budgets_s": sorted({float(r["budget_s"]) for r in rs}),
            "backends": sorted({str(r["backend"]) for r in rs}),
            "seeds": [min(int(r["seed"]) for r in rs), max(int(r["seed"]) for r in rs)] if rs else [],
            "crashed": sum(bool(r["error"]) for r in rs),
        })
    return rows


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f}"


def _ci(ci: Sequence[float]) -> str:
    return f"{100 * ci[0]:.0f}–{100 * ci[1]:.0f}"


def _num(d: dict[str, Any], key: str = "mean", fmt: str = "{:.1f}") -> str:
    v = d.get(key)
    return "-" if v is None else fmt.format(v)


def summary_tables(rows: Sequence[dict[str, Any]], budget_s: float | None = None) -> list[Any]:
    """Rich tables of :func:`summarise`'s rows: one per shape and noise setting, then the
    rejected samples by failure mode and the execution failures."""
    from rich import box
    from rich.table import Table

    tables = []
    for shape, noise in dict.fromkeys((r["shape"], r["noise"]) for r in rows):
        rs = [r for r in rows if r["shape"] == shape and r["noise"] == noise]
        title = f"Multi-step planning: {shape}s{', depth noise' if noise else ''}"
        t = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False, collapse_padding=True,
                  caption=(f"success: after execution, within {SUCCESS_CM:g} cm / {SUCCESS_DEG:g}° of the goal; plan: "
                           f"found within the budget{f' ({budget_s:g} s)' if budget_s else ''}, the paper's Table 1 "
                           f"rate; [95% Wilson]; time (median/mean) and samples over found plans; flips (goals on "
                           f"the opposite face) counted apart: successes/trials"),
                  caption_justify="left")
        for col in ("skel.", "sampler", "n", "success %", "plan %", "time s", "samples", "flips"):
            t.add_column(col, justify="left" if col in ("skel.", "sampler") else "right", no_wrap=True)
        for r in rs:
            t.add_row("→".join(r["skeleton"]), r["sampler"], str(r["trials"]),
                      f"{_pct(r['success_rate'])} [{_ci(r['success_ci95'])}]",
                      f"{_pct(r['plan_found_rate'])} [{_ci(r['plan_found_ci95'])}]",
                      f"{_num(r['planning_time_s'], 'median')}/{_num(r['planning_time_s'])}",
                      _num(r["samples_per_found_plan"], fmt="{:.0f}"),
                      f"{r['flip']['successes']}/{r['flip']['trials']}")
        tables.append(t)
    abbrev = {"precondition": "pre", "colliding_start": "start", "colliding_goal": "goal", "infeasible_path": "path",
              "no_sample": "none"}
    t = Table(title="Rejected samples by failure mode; failed trials", title_justify="left", box=box.SIMPLE_HEAD,
              pad_edge=False, collapse_padding=True,
              caption=", ".join(f"{v}: {k}" for k, v in abbrev.items()), caption_justify="left")
    for col in ("shape", "skel.", "sampler"):
        t.add_column(col, no_wrap=True)
    for m in MODES:
        t.add_column(abbrev[m], justify="right", no_wrap=True)
    t.add_column("failed trials")
    for r in rows:
        o = r["outcomes"]
        failed = [f"no plan {o['no_plan']}" if o.get("no_plan") else "",
                  ("missed " + ", ".join(f"{k} {v}" for k, v in r["missed_by_skill"].items())) if o.get("step_missed") else "",
                  f"off goal {o['off_goal']}" if o.get("off_goal") else "", f"crashed {o['crashed']}" if o.get("crashed") else ""]
        t.add_row(r["shape"] + ("+noise" if r["noise"] else ""), "→".join(r["skeleton"]), r["sampler"],
                  *(str(r["failures"].get(m, 0)) for m in MODES), "; ".join(f for f in failed if f) or "-")
    tables.append(t)
    return tables


# -------------------------------------------------------------------------------- files

def _csv_value(v: Any) -> Any:
    if isinstance(v, (dict, list)):
        return json.dumps(_jsonable(v), sort_keys=isinstance(v, dict))
    if v is None:
        return ""
    return v


def write_trials(records: Sequence[dict[str, Any]], out_dir: Path) -> dict[str, str]:
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = out_dir / "trials.csv", out_dir / "trials.json"
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in records:
            w.writerow({k: _csv_value(r.get(k)) for k in CSV_FIELDS})
    json_path.write_text(json.dumps(_jsonable([{k: r.get(k) for k in CSV_FIELDS} for r in records]), indent=1) + "\n")
    return {"csv": str(csv_path), "trials_json": str(json_path)}


def command_line(argv: Sequence[str] | None = None, prog: str = "rpo") -> str:
    """The command line of this process, as a shell would take it back."""
    args = list(sys.argv[1:] if argv is None else argv)
    return " ".join([prog, *(shlex.quote(a) for a in args)])


def multistep_command(*, skeletons: Iterable[str] | None = None, samplers: Iterable[str] | None = None,
                      ablations: Iterable[str] | None = None, overrides: Iterable[str] = (), trials: int = TRIALS,
                      seed: int = FIRST_SEED, budget_s: float = BUDGET_S, workers: int = 2, backend: str = "pybullet",
                      noise: bool = False, noise_set: Iterable[str] = (), shapes: Iterable[str] | None = None,
                      ranges: Iterable[str] = (), executor: str = "local", address: str | None = None,
                      out_dir: str | Path | None = None, command: str | None = None, console: Any = None,
                      extra_csv: str | Path | None = None) -> dict[str, Any]:
    """``rpo eval multistep``: check the options, run the trials (with a progress bar on
    ``console`` when given), write the files; returns the summary (``summary.json``)."""
    from .. import __version__
    from ..registry import get_registry

    if int(trials) < 1:
        raise RpoError(f"--trials must be at least 1, got {trials}")
    if not (float(budget_s) > 0 and math.isfinite(float(budget_s))):
        raise RpoError(f"--budget-s must be a positive number of seconds, got {budget_s}")
    if int(seed) < 0:
        raise RpoError(f"--seed must be 0 or more, got {seed}")
    if executor not in ("local", "ray"):
        raise RpoError(f"--executor must be local or ray, not {executor!r}")
    if int(workers) < 1:
        raise RpoError(f"--workers must be at least 1, got {workers}")
    if address and executor != "ray":
        raise RpoError("--address is for --executor ray")
    sks = parse_skeletons(skeletons)
    shp = parse_shapes(shapes)
    rg = parse_ranges(ranges, shp)
    ns = noise_settings(noise, noise_set)
    reg = get_registry()
    reg.get("backend", backend)  # unknown backend: one message listing the known ones
    specs = resolve_samplers(samplers, ablations, overrides, registry=reg)
    jobs, skipped = make_jobs(shp, sks, specs, trials=int(trials), seed=int(seed), budget_s=float(budget_s),
                              backend=backend, noise=ns, ranges=rg)
    if not jobs:
        raise RpoError("nothing to run: every skeleton asked for is skipped for these shapes ("
                       + "; ".join(f"{s['shape']} {s['skeleton']}: {s['reason']}" for s in skipped) + ")")
    out = Path(out_dir) if out_dir is not None else Path("runs") / f"multistep-{time.strftime('%Y%m%d-%H%M%S')}"
    if out.exists() and not out.is_dir():
        raise RpoError(f"--out {out} is a file, not a folder")
    if (out / "summary.json").exists() or (out / "trials.jsonl").exists():
        raise RpoError(f"--out {out} already holds multi-step results; give another folder")
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RpoError(f"--out {out}: cannot create the folder ({exc.strerror or exc})") from None
    protocol = {"skeletons": sks, "shapes": shp, "ranges": rg, "trials": int(trials), "first_seed": int(seed),
                "seeds": [int(seed), int(seed) + int(trials) - 1], "budget_s": float(budget_s), "backend": backend,
                "noise": ns, "success_cm": SUCCESS_CM, "success_deg": SUCCESS_DEG, "skipped": skipped,
                "executor": executor, "workers": int(workers),
                "skills": {f"{s}/{k}": skeleton_skills(k, s) for s in shp for k in sks if (s, k) not in SKIPPED}}
    summary: dict[str, Any] = {
        "kind": "multistep", "version": __version__, "command": command or command_line(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "protocol": protocol,
        "samplers": [{"label": s.label, "sampler": s.sampler, "settings": dict(s.settings), "source": s.source}
                     for s in specs]}
    live = (out / "trials.jsonl").open("a")
    wins: dict[str, list[int]] = {s.label: [0, 0, 0] for s in specs}
    t0 = time.perf_counter()
    records: list[dict[str, Any]] = []
    interrupted = False

    def on_trial(rec: dict[str, Any], done: int, total: int) -> None:
        live.write(json.dumps(_jsonable({k: rec.get(k) for k in CSV_FIELDS})) + "\n")
        live.flush()
        records.append(rec)
        w = wins[rec["sampler"]]
        w[0] += int(bool(rec["success"]))
        w[1] += int(bool(rec["plan_found"]))
        w[2] += 1
        if console is not None:
            prog.update(bar, completed=done, info=", ".join(f"{k} {a}/{b}/{n}" for k, (a, b, n) in wins.items()))

    try:
        if console is None:
            records_sorted = run_multistep(jobs, workers=workers, executor=executor, address=address, on_trial=on_trial)
        else:
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                       TimeRemainingColumn)

            console.print(f"{len(jobs)} trials: {', '.join(shp)} × {', '.join(sks)} × {', '.join(s.label for s in specs)}, "
                          f"seeds {seed}–{seed + trials - 1}, budget {budget_s:g} s"
                          f"{', depth noise' if ns else ''}, {workers} workers ({executor}); results in {out}/")
            for s in skipped:
                console.print(f"[yellow]skipped[/] {s['shape']} {s['skeleton']}: {s['reason']}")
            with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                          TextColumn("{task.fields[info]} (success/plan/n)"), TimeElapsedColumn(), TimeRemainingColumn(),
                          console=console) as prog:
                bar = prog.add_task("trials", total=len(jobs), info="")
                records_sorted = run_multistep(jobs, workers=workers, executor=executor, address=address,
                                               on_trial=on_trial)
    except RpoError:
        live.close()
        if not records:  # stopped before any trial ended: leave no results behind
            (out / "trials.jsonl").unlink(missing_ok=True)
            if created and not any(out.iterdir()):
                out.rmdir()
        raise
    except KeyboardInterrupt:
        interrupted = True
        rank = {(j.shape, j.skeleton, j.seed, j.spec.label): j.index for j in jobs}
        records_sorted = sorted(records, key=lambda r: rank.get((r["shape"], r["skeleton"], r["seed"], r["sampler"]), 0))
    finally:
        live.close()
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    summary["interrupted"] = interrupted
    summary["rows"] = summarise(records_sorted)
    crashed = [r for r in records_sorted if r["error"]]
    summary["crashed_example"] = crashed[0]["error"] if crashed else None
    files = write_trials(records_sorted, out)
    if extra_csv is not None:
        import shutil

        Path(extra_csv).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(files["csv"], extra_csv)
        files["extra_csv"] = str(extra_csv)
    files["summary_json"] = str(out / "summary.json")
    summary["files"] = files
    (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    if interrupted:
        raise KeyboardInterrupt
    return summary


def to_json(summary: dict[str, Any]) -> str:
    return json.dumps(_jsonable(summary), indent=2)
