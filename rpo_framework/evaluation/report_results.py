"""Reading and merging the results ``rpo eval report`` takes.

The folders (or their files) of ``rpo eval multistep`` and ``rpo eval single-step``, read
into one :class:`Results`: multi-step trial records typed as the run wrote them
(:func:`normalise_record`), merged to one per trial key (:func:`merge`), single-step rows
per (skill, sampler label), the :class:`Source` each came from, and the warnings.
"""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from ..errors import RpoError
from .multistep_records import CSV_FIELDS, KEY_FIELDS, trial_key
from .problems import SKELETONS


#: Fields whose difference makes two records of one trial disagree.
OUTCOME_FIELDS = ("plan_found", "success", "samples", "error")
#: Largest result file read (bytes).
MAX_RESULT_BYTES = 512 << 20
_BOOL = {"true": True, "false": False, "1": True, "0": False, "": False}
_JSON_FIELDS = ("skills", "settings", "object", "samples_per_step", "failures", "failures_by_step")
_NUM_FIELDS = ("planning_time_s", "pose_error_cm", "pose_error_deg", "wall_s", "budget_s")
_INT_FIELDS = ("seed", "samples", "proposals", "dead_ends", "steps_executed", "replans", "retries")
_OPT_INT_FIELDS = ("failed_step",)


@dataclass
class Source:
    """One result read: where from, its command line and wall time when recorded."""

    path: str
    kind: str  # "multistep" | "single-step"
    command: str | None = None
    wall_s: float | None = None
    trials: int = 0
    note: str = ""


@dataclass
class Results:
    records: list[dict[str, Any]] = field(default_factory=list)  # merged multi-step trials ("_source": index)
    single: list[dict[str, Any]] = field(default_factory=list)  # single-step rows (+ "skill", "_source")
    sources: list[Source] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    duplicates: int = 0
    conflicts: int = 0


def _read_text(path: Path) -> str:
    try:
        if path.stat().st_size > MAX_RESULT_BYTES:
            raise RpoError(f"{path}: larger than {MAX_RESULT_BYTES >> 20} MiB, not a result file")
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise RpoError(f"{path}: not a text file (expected JSON or CSV results)") from None
    except OSError as exc:
        raise RpoError(f"{path}: cannot read it ({exc.strerror or exc})") from None


def _read_json(path: Path) -> Any:
    try:
        return json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise RpoError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None


def _as_bool(v: Any) -> bool:
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)):
        return bool(v)
    s = str(v).strip().lower()
    if s not in _BOOL:
        raise ValueError(f"not a boolean: {v!r}")
    return _BOOL[s]


def _as_num(v: Any) -> float | None:
    if v is None or (isinstance(v, str) and not v.strip()):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def normalise_record(raw: dict[str, Any], where: str) -> dict[str, Any]:
    """A multi-step trial record from JSON or CSV, typed as :func:`~rpo_framework.
    evaluation.multistep_trials.run_trial` makes it; one :class:`RpoError` naming ``where``
    when it is not one."""
    if not isinstance(raw, dict):
        raise RpoError(f"{where}: expected a trial record (a mapping), got {type(raw).__name__}")
    missing = [k for k in (*KEY_FIELDS, "plan_found", "success") if k not in raw]
    if missing:
        raise RpoError(f"{where}: not a multi-step trial record (no {', '.join(missing)}); "
                       f"expected the output of rpo eval multistep")
    rec: dict[str, Any] = {k: raw.get(k) for k in CSV_FIELDS}
    try:
        for k in _JSON_FIELDS:
            v = rec.get(k)
            if isinstance(v, str):
                rec[k] = json.loads(v) if v.strip() else None
        for k in ("noise", "flip", "plan_found", "success", "contact_lost"):
            rec[k] = _as_bool(rec.get(k) if rec.get(k) is not None else False)
        for k in _NUM_FIELDS:
            rec[k] = _as_num(rec.get(k))
        for k in _INT_FIELDS:
            v = rec.get(k)
            rec[k] = 0 if v in (None, "") else int(float(v))
        for k in _OPT_INT_FIELDS:
            v = rec.get(k)
            rec[k] = None if v in (None, "") else int(float(v))
    except (ValueError, TypeError, json.JSONDecodeError) as exc:
        raise RpoError(f"{where}: a malformed trial record ({exc})") from None
    rec["skills"] = list(rec.get("skills") or SKELETONS.get(str(rec["skeleton"]), []))
    rec["settings"] = dict(rec.get("settings") or {})
    rec["failures"] = {str(k): int(v) for k, v in (rec.get("failures") or {}).items()}
    rec["failures_by_step"] = list(rec.get("failures_by_step") or [])
    rec["samples_per_step"] = list(rec.get("samples_per_step") or [])
    for k in ("shape", "skeleton", "sampler", "sampler_name", "outcome", "failed_skill", "exec_reason", "error",
              "backend"):
        rec[k] = "" if rec.get(k) is None else str(rec[k])
    rec["sampler_name"] = rec["sampler_name"] or rec["sampler"]
    rec["outcome"] = rec["outcome"] or ("success" if rec["success"] else "no_plan" if not rec["plan_found"] else "off_goal")
    return rec


def _read_trials_file(path: Path) -> list[dict[str, Any]]:
    if path.suffix == ".csv":
        text = _read_text(path)
        rows = list(csv.DictReader(text.splitlines()))
        return [normalise_record(r, f"{path} row {i + 2}") for i, r in enumerate(rows)]
    if path.suffix == ".jsonl":
        out = []
        lines = _read_text(path).splitlines()
        for i, line in enumerate(lines):
            if not line.strip():
                continue
            try:
                raw = json.loads(line)
            except json.JSONDecodeError:
                if i == len(lines) - 1:  # the last line, cut by an interruption
                    continue
                raise RpoError(f"{path} line {i + 1}: not valid JSON") from None
            out.append(normalise_record(raw, f"{path} line {i + 1}"))
        return out
    data = _read_json(path)
    if not isinstance(data, list):
        raise RpoError(f"{path}: expected a list of trial records")
    return [normalise_record(r, f"{path} record {i}") for i, r in enumerate(data)]


def _is_single_step(data: Any) -> bool:
    return isinstance(data, dict) and "skill" in data and isinstance(data.get("samplers"), list) and \
        isinstance(data.get("protocol"), dict)


def _read_one(path: Path, res: Results) -> None:
    if not path.exists():
        raise RpoError(f"{path}: no such file or folder")
    folder = path if path.is_dir() else None
    if folder is not None:
        summary_path = folder / "summary.json"
        if summary_path.is_file():
            path = summary_path
        else:
            for name in ("trials.json", "trials.jsonl", "trials.csv"):
                if (folder / name).is_file():
                    recs = _read_trials_file(folder / name)
                    res.sources.append(Source(str(folder), "multistep", trials=len(recs),
                                              note="no summary.json (an interrupted run?): command not recorded"))
                    _add_records(res, recs)
                    return
            raise RpoError(f"{folder}: holds no results (no summary.json, trials.json, trials.jsonl or trials.csv)")
    if path.suffix in (".csv", ".jsonl"):
        recs = _read_trials_file(path)
        res.sources.append(Source(str(path), "multistep", trials=len(recs)))
        _add_records(res, recs)
        return
    if path.suffix != ".json":
        raise RpoError(f"{path}: not a result file (expected a folder, *.json, *.csv or *.jsonl)")
    data = _read_json(path)
    if isinstance(data, list):
        recs = [normalise_record(r, f"{path} record {i}") for i, r in enumerate(data)]
        res.sources.append(Source(str(path), "multistep", trials=len(recs)))
        _add_records(res, recs)
    elif isinstance(data, dict) and data.get("kind") == "multistep":
        trials_path = None
        for name in ("trials.json", "trials.jsonl", "trials.csv"):
            if (path.parent / name).is_file():
                trials_path = path.parent / name
                break
        if trials_path is None:
            raise RpoError(f"{path}: a multi-step summary without its trials.json beside it")
        recs = _read_trials_file(trials_path)
        res.sources.append(Source(str(path.parent), "multistep", command=data.get("command"), wall_s=data.get("wall_s"),
                                  trials=len(recs), note="interrupted" if data.get("interrupted") else ""))
        _add_records(res, recs)
    elif _is_single_step(data):
        idx = len(res.sources)
        res.sources.append(Source(str(path.parent), "single-step", command=data.get("command"),
                                  wall_s=data.get("wall_s"), trials=sum(int(r.get("trials") or 0) for r in data["samplers"])))
        have = {(r["skill"], r["label"]) for r in res.single}
        for r in data["samplers"]:
            if not isinstance(r, dict) or "label" not in r or "success_rate" not in r:
                raise RpoError(f"{path}: a malformed single-step row")
            key = (data["skill"], r["label"])
            if key in have:
                res.warnings.append(f"single-step {key[0]} / {key[1]} given twice: kept the first ({path} left out)")
                continue
            res.single.append({**r, "skill": data["skill"], "protocol": data["protocol"], "_source": idx})
    else:
        raise RpoError(f"{path}: not a result of rpo eval multistep or rpo eval single-step")


def _add_records(res: Results, recs: list[dict[str, Any]]) -> None:
    idx = len(res.sources) - 1
    for r in recs:
        r["_source"] = idx
    res.records.extend(recs)


def merge(records: Sequence[dict[str, Any]]) -> tuple[list[dict[str, Any]], int, int]:
    """One record per trial key (:func:`~rpo_framework.evaluation.multistep_records.
    trial_key`), the first one kept; returns (merged, duplicates dropped, duplicates that
    disagree with the kept one on :data:`OUTCOME_FIELDS`)."""
    kept: dict[tuple, dict[str, Any]] = {}
    dup = conflicts = 0
    for r in records:
        k = trial_key(r)
        if k in kept:
            dup += 1
            if any(kept[k].get(f) != r.get(f) for f in OUTCOME_FIELDS):
                conflicts += 1
            continue
        kept[k] = r
    return list(kept.values()), dup, conflicts


def load_results(paths: Iterable[str | Path]) -> Results:
    """Read and merge every result in ``paths`` (:class:`RpoError` for a path that is not a
    result, or when nothing was found)."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise RpoError("name at least one result folder or file")
    res = Results()
    for p in paths:
        _read_one(p, res)
    res.records, res.duplicates, res.conflicts = merge(res.records)
    if res.duplicates:
        res.warnings.append(f"{res.duplicates} multi-step trials given more than once were merged (the first kept)"
                            + (f"; {res.conflicts} of them disagreed with the kept one" if res.conflicts else ""))
    if not res.records and not res.single:
        raise RpoError("no results in " + ", ".join(map(str, paths)) + " (empty result files)")
    budgets = Counter((r["shape"], r["skeleton"], r["sampler"], bool(r["noise"]), r["budget_s"]) for r in res.records)
    mixed = Counter(k[:4] for k in budgets)
    for k, n in mixed.items():
        if n > 1:
            bs = sorted(b[4] for b in budgets if b[:4] == k and b[4] is not None)
            res.warnings.append(f"{k[0]} {k[1]} {k[2]}{' (noise)' if k[3] else ''}: trials of different budgets merged "
                                f"({', '.join(f'{b:g} s' for b in bs)})")
    return res
