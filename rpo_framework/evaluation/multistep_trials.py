"""One trial of ``rpo eval multistep``: its job (:class:`MultistepJob`), the attribution of
rejected samples to skeleton steps (:class:`StepFailures`), planning, executing and
measuring one problem (:func:`run_trial`), and the run's jobs (:func:`make_jobs`).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Sequence

from ..errors import RpoError
from ..session import replan_count
from .multistep_records import BUDGET_S, MODES
from .problems import SKELETONS, SKIPPED, is_flip, random_problem
from .single_step import SamplerSpec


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
            "exec_reason": "", "planning_time_s": None, "samples": 0, "samples_per_step": [], "proposals": 0, "dead_ends": 0, "failures": {},
            "failures_by_step": [], "pose_error_cm": None, "pose_error_deg": None, "steps_executed": 0,
            "contact_lost": False, "replans": 0, "retries": 0, "wall_s": 0.0, "error": ""}


def run_trial(job: MultistepJob) -> dict[str, Any]:
    """Plan, execute and measure one problem with one sampler, in a fresh scene; returns
    its record (:data:`~rpo_framework.evaluation.multistep_records.CSV_FIELDS`). An
    :class:`RpoError` (e.g. a learned sampler without a trained model for a skill) is
    returned under ``"fatal"``; any other exception under ``"error"`` (the trial counts
    as a failure, outcome ``crashed``)."""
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
                   proposals=int(stats.get("proposals") or 0), dead_ends=int(stats.get("dead_ends") or 0),
                   failures={m: int(v) for m, v in (d["failures"] or {}).items() if v},
                   pose_error_cm=d["pose_error_cm"], pose_error_deg=d["pose_error_deg"],
                   steps_executed=len(d["executed"]), replans=replan_count(d["replans"]),
                   retries=sum(bool(r.get("retry")) for r in d["replans"] or []),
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
