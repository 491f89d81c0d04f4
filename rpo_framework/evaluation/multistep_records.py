"""The per-trial record of ``rpo eval multistep``: the protocol's defaults, the failure
modes and outcomes, the record's fields (:data:`CSV_FIELDS`) and key (:func:`trial_key`),
and writing the records as ``trials.csv`` / ``trials.json`` (:func:`write_trials`).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any, Sequence

from .single_step import _jsonable


#: Defaults of the protocol (the paper: 200 problems per skeleton, a 5 minute budget).
TRIALS, FIRST_SEED, BUDGET_S = 30, 1000, 60.0
#: Failure modes of the planner (``FailureMode`` values), in table order.
MODES = ("precondition", "colliding_start", "colliding_goal", "infeasible_path", "no_sample")
#: What became of a trial.
OUTCOMES = ("success", "no_plan", "step_missed", "off_goal", "crashed")

#: Per-trial CSV columns, in order (JSON-encoded where a value is a list or a mapping).
CSV_FIELDS = ["shape", "skeleton", "skills", "sampler", "sampler_name", "settings", "seed", "noise", "flip",
              "object", "budget_s", "backend", "plan_found", "success", "outcome", "failed_step", "failed_skill", "exec_reason",
              "planning_time_s", "samples", "samples_per_step", "proposals", "dead_ends", "failures", "failures_by_step", "pose_error_cm",
              "pose_error_deg", "steps_executed", "contact_lost", "replans", "retries", "wall_s", "error"]
#: Columns that measure time, not outcome (they differ between otherwise identical runs).
TIMING_FIELDS = ("planning_time_s", "wall_s")
#: The fields that name a trial: results merged from several runs keep one record per key.
KEY_FIELDS = ("shape", "skeleton", "sampler", "seed", "noise")


def trial_key(rec: dict[str, Any]) -> tuple:
    """``(shape, skeleton, sampler, seed, noise)`` of a trial record."""
    return (str(rec["shape"]), str(rec["skeleton"]), str(rec["sampler"]), int(rec["seed"]), bool(rec["noise"]))


def job_key(job: Any) -> tuple:
    """The :func:`trial_key` of the record a job (``MultistepJob``) will give."""
    return (str(job.shape), str(job.skeleton), str(job.spec.label), int(job.seed), job.noise is not None)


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
