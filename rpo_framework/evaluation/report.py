"""``rpo eval report``: one Markdown report, with plots, from evaluation results.

Reads the folders (or their files) of ``rpo eval multistep`` (``summary.json`` with
``trials.json``, or a ``trials.json`` / ``trials.csv`` / ``trials.jsonl`` alone) and of
``rpo eval single-step`` (its folder or ``summary.json``). Multi-step trials of several
results (runs split by seed ranges, by sampler, noise or shape) are merged: one trial
per ``(shape, skeleton, sampler, seed, noise)`` (:data:`~rpo_framework.evaluation.
multistep.KEY_FIELDS`), the first given wins; duplicates, and duplicates that disagree,
are counted in the report's warnings. Single-step rows are kept per (skill, sampler
label), the first given winning likewise.

The report (``REPORT.md``, plots in ``report-plots/``, the numbers in ``report.json``)
has: Table 1 beside the paper's (cuboids, no noise); the noise table; the shape table;
failure modes by skill (and the paper's failure and samples tables); the single-step
table and Fig. 4-style bar charts; and one line per claim of the paper, *holds*, *does
not hold* or *not measured*, with its numbers (:func:`claims`). Each table names the
commands that produced its data, as the results recorded them.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from ..errors import RpoError
from . import paper
from .multistep_records import CSV_FIELDS, KEY_FIELDS, MODES, trial_key
from .multistep_summary import summarise
from .problems import SKELETONS

#: Fields whose difference makes two records of one trial disagree.
OUTCOME_FIELDS = ("plan_found", "success", "samples", "error")
#: Largest result file read (bytes).
MAX_RESULT_BYTES = 512 << 20
_BOOL = {"true": True, "false": False, "1": True, "0": False, "": False}
_JSON_FIELDS = ("skills", "settings", "object", "samples_per_step", "failures", "failures_by_step")
_NUM_FIELDS = ("planning_time_s", "pose_error_cm", "pose_error_deg", "wall_s", "budget_s")
_INT_FIELDS = ("seed", "samples", "steps_executed", "replans")
_OPT_INT_FIELDS = ("failed_step",)


# --------------------------------------------------------------------------- reading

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
    evaluation.multistep.run_trial` makes it; one :class:`RpoError` naming ``where``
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
    """One record per trial key (:func:`~rpo_framework.evaluation.multistep.trial_key`),
    the first one kept; returns (merged, duplicates dropped, duplicates that disagree
    with the kept one on :data:`OUTCOME_FIELDS`)."""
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


# ----------------------------------------------------------------------------- roles

def multistep_role(row: dict[str, Any]) -> str | None:
    """``learned`` (gat_cvae, joint mask: the paper's method), ``heuristic`` or None."""
    name, variant = row.get("sampler_name"), (row.get("settings") or {}).get("variant")
    if name == "gat_cvae" and variant in (None, "joint_mask"):
        return "learned"
    if name == "heuristic":
        return "heuristic"
    return None


def single_step_role(row: dict[str, Any]) -> str | None:
    """The Fig. 4 row a single-step sampler stands for (``gat_joint_mask``,
    ``gat_indep_mask``, ``gat_joint_trans``, ``pointnet``, ``heuristic``) or None."""
    name, variant = row.get("sampler"), (row.get("settings") or {}).get("variant")
    if name == "gat_cvae":
        return {None: "gat_joint_mask", "joint_mask": "gat_joint_mask", "indep_mask": "gat_indep_mask",
                "joint_trans": "gat_joint_trans"}.get(variant)
    if name == "pointnet_cvae":
        return "pointnet"
    if name == "heuristic":
        return "heuristic"
    return None


# ---------------------------------------------------------------------------- claims

def _p(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def _rate_ci(rate: float | None, ci: Sequence[float], n: int) -> str:
    return f"{_p(rate)} [{100 * ci[0]:.0f}–{100 * ci[1]:.0f}] (n={n})"


def _signed(x: float) -> str:
    return f"{round(x, 1) + 0.0:+.1f}"  # no "-0.0"


def _apart(a_ci: Sequence[float], b_ci: Sequence[float]) -> bool:
    return a_ci[0] > b_ci[1] or b_ci[0] > a_ci[1]


def _first(rows: Iterable[dict[str, Any]], **match: Any) -> dict[str, Any] | None:
    for r in rows:
        if all(r.get(k) == v for k, v in match.items()):
            return r
    return None


def claims(ms_rows: Sequence[dict[str, Any]], single_rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """For each of the paper's claims: ``{claim, verdict, numbers, rule}``; the verdict is
    ``holds``, ``does not hold`` or ``not measured``.

    * single-step orderings (:data:`~rpo_framework.evaluation.paper.SINGLE_STEP_CLAIMS`):
      the better row's success rate is above the worse one's on every skill of the claim
      where both were measured;
    * learned > heuristic, multi-step: on cuboids without noise, the learned sampler's
      plan-found rate (the paper's metric) is above the heuristic's on every skeleton
      where both were measured (success after execution given with it);
    * robustness to noise: the learned sampler's plan-found rate *and* success after
      execution with noise are at most :data:`~rpo_framework.evaluation.paper.
      NOISE_TOLERANCE_POINTS` points below those without, on every skeleton measured
      both ways.

    Where the 95% Wilson intervals of a comparison are apart, the numbers say so."""
    out = []
    for name, better, worse, skills, says in paper.SINGLE_STEP_CLAIMS:
        parts, ok = [], []
        for skill in skills:
            rs = [r for r in single_rows if r["skill"] == skill]
            b = next((r for r in rs if single_step_role(r) == better), None)
            w = next((r for r in rs if single_step_role(r) == worse), None)
            if b is None or w is None or b["success_rate"] is None or w["success_rate"] is None:
                continue
            holds = b["success_rate"] > w["success_rate"]
            ok.append(holds)
            extra = ""
            if name == "joint > indep":
                extra = f"; feasible within 15: {_p(b.get('feasible_rate'))} vs {_p(w.get('feasible_rate'))}"
            parts.append(f"{skill}: {b['label']} {_rate_ci(b['success_rate'], b['success_ci95'], b['trials'])} vs "
                         f"{w['label']} {_rate_ci(w['success_rate'], w['success_ci95'], w['trials'])}"
                         f"{' (intervals apart)' if _apart(b['success_ci95'], w['success_ci95']) else ' (intervals overlap)'}"
                         f"{extra}")
        verdict = "not measured" if not ok else ("holds" if all(ok) else "does not hold")
        out.append({"claim": name, "verdict": verdict, "numbers": "; ".join(parts) or "no single-step rows of both samplers",
                    "rule": f"single-step success of {better} above {worse} on {', '.join(skills)} (where measured); "
                            f"the paper: {says}"})
    # multi-step: learned > heuristic
    parts, ok = [], []
    base = [r for r in ms_rows if r["shape"] == "cuboid" and not r["noise"]]
    for sk in SKELETONS:
        le = next((r for r in base if r["skeleton"] == sk and multistep_role(r) == "learned"), None)
        he = next((r for r in base if r["skeleton"] == sk and multistep_role(r) == "heuristic"), None)
        if le is None or he is None:
            continue
        ok.append(le["plan_found_rate"] > he["plan_found_rate"])
        parts.append(f"{sk}: plan found {_rate_ci(le['plan_found_rate'], le['plan_found_ci95'], le['trials'])} vs "
                     f"{_rate_ci(he['plan_found_rate'], he['plan_found_ci95'], he['trials'])}"
                     f"{' (intervals apart)' if _apart(le['plan_found_ci95'], he['plan_found_ci95']) else ''}, "
                     f"success after execution {_p(le['success_rate'])} vs {_p(he['success_rate'])}")
    out.append({"claim": "learned > heuristic (multi-step)",
                "verdict": "not measured" if not ok else ("holds" if all(ok) else "does not hold"),
                "numbers": "; ".join(parts) or "no multi-step rows of gat_cvae and heuristic on cuboids",
                "rule": "cuboids, no noise: learned (gat_cvae) plan-found rate above the heuristic's on every skeleton "
                        "measured; the paper: 96.9/95.9/86.9 % vs 32.2/70.4/54.3 % (Table 1)"})
    # noise
    parts, ok = [], []
    tol = paper.NOISE_TOLERANCE_POINTS
    for sk in SKELETONS:
        clean = next((r for r in ms_rows if r["shape"] == "cuboid" and not r["noise"] and r["skeleton"] == sk
                      and multistep_role(r) == "learned"), None)
        noisy = next((r for r in ms_rows if r["shape"] == "cuboid" and r["noise"] and r["skeleton"] == sk
                      and multistep_role(r) == "learned"), None)
        if clean is None or noisy is None:
            continue
        d_plan = 100 * (clean["plan_found_rate"] - noisy["plan_found_rate"])
        d_ok = 100 * (clean["success_rate"] - noisy["success_rate"])
        ok.append(d_plan <= tol and d_ok <= tol)
        parts.append(f"{sk}: plan found {_p(clean['plan_found_rate'])} → {_p(noisy['plan_found_rate'])} with noise "
                     f"({_signed(-d_plan)} points), success {_p(clean['success_rate'])} → {_p(noisy['success_rate'])} "
                     f"({_signed(-d_ok)} points; n={clean['trials']}/{noisy['trials']})")
    out.append({"claim": "robust to depth noise",
                "verdict": "not measured" if not ok else ("holds" if all(ok) else "does not hold"),
                "numbers": "; ".join(parts) or "no learned multi-step rows on cuboids both with and without noise",
                "rule": f"learned sampler, cuboids: plan found and success after execution with noise at most {tol:g} "
                        f"points below without, on every skeleton measured; the paper: within 3 points "
                        f"(94.5/95.9/87.9 % vs 96.9/95.9/86.9 %)"})
    return out


# ----------------------------------------------------------------------------- plots

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _err(rows: Sequence[dict[str, Any]], rate: str, ci: str):
    import numpy as np

    return np.array([[100 * ((r[rate] or 0) - r[ci][0]) for r in rows],
                     [100 * (r[ci][1] - (r[rate] or 0)) for r in rows]]).clip(min=0.0)


def _grouped_bars(ax, groups: list[str], series: list[str], rows_of, rate: str, ci: str, title: str,
                  paper_of=None):
    """Bars of ``rate`` (with its interval) per group (x) and series (colour); ``paper_of(
    group, series)`` gives a paper value (percent) drawn as a black tick."""
    import numpy as np

    plt = _plt()
    n = max(1, len(series))
    width = 0.8 / n
    x = np.arange(len(groups))
    for k, s in enumerate(series):
        rs = [rows_of(g, s) for g in groups]
        vals = [np.nan if r is None or r[rate] is None else 100 * r[rate] for r in rs]
        err = _err([r if r is not None else {rate: 0, ci: [0, 0]} for r in rs], rate, ci)
        pos = x - 0.4 + width * (k + 0.5)
        ax.bar(pos, vals, width, yerr=err, capsize=3, label=s, color=plt.get_cmap("tab10")(k % 10),
               edgecolor="black", linewidth=0.5)
        if paper_of is not None:
            for xi, g in zip(pos, groups):
                pv = paper_of(g, s)
                if pv is not None:
                    ax.plot([xi - width / 2, xi + width / 2], [pv, pv], color="black", linewidth=2)
    ax.set_xticks(x, groups, fontsize=8)
    ax.set_ylim(0, 112)
    ax.set_ylabel("%")
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)


def _legend_below(ax) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14),
                  ncol=min(4, len(labels)), frameon=False)


def plot_table1(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    plt = _plt()
    groups = [sk for sk in SKELETONS if any(r["skeleton"] == sk for r in rows)]
    series = list(dict.fromkeys(r["sampler"] for r in rows))

    def rows_of(g, s):
        return _first(rows, skeleton=g, sampler=s)

    def paper_of(g, s):
        r = rows_of(g, s)
        role = multistep_role(r) if r else None
        return paper.TABLE1[(role, g)]["success"] if role else None

    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    _grouped_bars(axs[0], ["→".join(g) for g in groups], series, lambda g, s: rows_of(g.replace("→", ""), s),
                  "plan_found_rate", "plan_found_ci95", "plan found within the budget\n(black: the paper's Table 1)",
                  lambda g, s: paper_of(g.replace("→", ""), s))
    _grouped_bars(axs[1], ["→".join(g) for g in groups], series, lambda g, s: rows_of(g.replace("→", ""), s),
                  "success_rate", "success_ci95", "success after execution (≤ 3 cm / 20°)")
    _legend_below(axs[0])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_planning_time(records: Sequence[dict[str, Any]], rows: Sequence[dict[str, Any]], path: Path) -> Path:
    plt = _plt()
    labels, data = [], []
    for r in rows:
        ts = [x["planning_time_s"] for x in records if x["shape"] == r["shape"] and bool(x["noise"]) == r["noise"]
              and x["skeleton"] == r["skeleton"] and x["sampler"] == r["sampler"] and x["plan_found"]
              and x["planning_time_s"] is not None]
        labels.append(f"{'→'.join(r['skeleton'])}\n{r['sampler']}")
        data.append(ts or [float("nan")])
    fig, ax = plt.subplots(figsize=(max(5.0, 1.0 * len(labels) + 1.5), 4))
    ax.boxplot(data, showmeans=True)
    ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7)
    ax.set_ylabel("planning time of found plans (s)")
    ax.set_title("planning time (box: quartiles, line: median, triangle: mean)", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_noise(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    plt = _plt()
    samplers = list(dict.fromkeys(r["sampler"] for r in rows if r["noise"]))
    groups = [sk for sk in SKELETONS if any(r["skeleton"] == sk for r in rows)]
    fig, axs = plt.subplots(1, len(samplers), figsize=(5.5 * len(samplers), 4), squeeze=False)
    for ax, s in zip(axs[0], samplers):
        def rows_of(g, series, s=s):
            return _first(rows, skeleton=g.replace("→", ""), sampler=s, noise=(series == "noise"))

        def paper_of(g, series, s=s):
            r = rows_of(g, series)
            if r is None or multistep_role(r) != "learned":
                return None
            sk = g.replace("→", "")
            return paper.NOISY[sk]["success"] if series == "noise" else paper.TABLE1[("learned", sk)]["success"]

        _grouped_bars(ax, ["→".join(g) for g in groups], ["no noise", "noise"], rows_of, "plan_found_rate",
                      "plan_found_ci95", f"{s}: plan found, without and with depth noise\n(black: the paper's)", paper_of)
        _legend_below(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_shapes(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    plt = _plt()
    groups = list(dict.fromkeys(f"{r['shape']}\n{'→'.join(r['skeleton'])}" for r in rows))
    series = list(dict.fromkeys(r["sampler"] for r in rows))

    def rows_of(g, s):
        shape, sk = g.split("\n")
        return _first(rows, shape=shape, skeleton=sk.replace("→", ""), sampler=s)

    fig, axs = plt.subplots(1, 2, figsize=(max(8.0, 1.3 * len(groups) + 3), 4))
    _grouped_bars(axs[0], groups, series, rows_of, "plan_found_rate", "plan_found_ci95", "plan found")
    _grouped_bars(axs[1], groups, series, rows_of, "success_rate", "success_ci95", "success after execution")
    _legend_below(axs[0])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_failures(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Stacked bars: rejected samples by failure mode, per skeleton step (skill), as a
    share of the samples drawn in that step (what is left to 100 % passed), one panel
    per (shape, noise, skeleton)."""
    import numpy as np

    plt = _plt()
    panels = list(dict.fromkeys((r["shape"], r["noise"], r["skeleton"]) for r in rows))
    cols = min(3, len(panels))
    nrows = math.ceil(len(panels) / cols)
    width = 5.2 * cols + 1.8  # the legend on the right
    fig, axs = plt.subplots(nrows, cols, figsize=(width, 3.8 * nrows), squeeze=False)
    cmap = plt.get_cmap("Set2")
    for ax, (shape, noise, sk) in zip(axs.flat, panels):
        rs = [r for r in rows if r["shape"] == shape and r["noise"] == noise and r["skeleton"] == sk]
        labels, stacks = [], {m: [] for m in MODES}
        for r in rs:
            for st in r["failures_by_step"]:
                labels.append(f"{r['sampler']}\n{st['step'] + 1}: {st['skill']}")
                total = st.get("samples") or sum(st.get(m, 0) for m in MODES) or 1
                for m in MODES:
                    stacks[m].append(100 * st.get(m, 0) / total)
        x = np.arange(len(labels))
        bottom = np.zeros(len(labels))
        for k, m in enumerate(MODES):
            vals = np.array(stacks[m])
            if vals.size and vals.any():
                ax.bar(x, vals, bottom=bottom, label=m, color=cmap(k), edgecolor="black", linewidth=0.3)
                bottom += vals
        ax.set_xticks(x, labels, fontsize=6, rotation=30, ha="right")
        ax.set_ylabel("% of the step's samples")
        ax.set_title(f"{shape}{' (noise)' if noise else ''} {'→'.join(sk)}", fontsize=9)
        ax.set_ylim(0, 105)
    for ax in list(axs.flat)[len(panels):]:
        ax.axis("off")
    handles, names = [], []
    for ax in axs.flat:
        for h, n in zip(*ax.get_legend_handles_labels()):
            if n not in names:
                handles.append(h)
                names.append(n)
    if handles:
        fig.legend(handles, names, loc="center right", fontsize=7)
    fig.suptitle("samples rejected, by failure mode and skeleton step", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1 - 1.7 / width, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_fig4(single: Sequence[dict[str, Any]], path: Path) -> Path:
    """Figure 4 style: single-step success per skill (one panel each), a bar per sampler
    with its 95% Wilson interval."""
    import numpy as np

    plt = _plt()
    order = ["grasp_reorient", "push_right", "pull_right"]
    skills = sorted(dict.fromkeys(r["skill"] for r in single), key=lambda s: (order.index(s) if s in order else 9, s))
    labels = list(dict.fromkeys(r["label"] for r in single))
    fig, axs = plt.subplots(1, len(skills), figsize=(max(4.0, 0.9 * len(labels) + 2) * len(skills), 4), squeeze=False)
    for ax, skill in zip(axs[0], skills):
        rs = [r for r in single if r["skill"] == skill]
        x = np.arange(len(rs))
        vals = [100 * (r["success_rate"] or 0) for r in rs]
        colors = [plt.get_cmap("tab10")(labels.index(r["label"]) % 10) for r in rs]
        ax.bar(x, vals, yerr=_err(rs, "success_rate", "success_ci95"), capsize=4, color=colors, edgecolor="black",
               linewidth=0.5)
        for xi, v, r in zip(x, vals, rs):
            ax.text(xi, min(100 * r["success_ci95"][1] + 1.5, 104), f"{v:.0f}", ha="center", fontsize=8)
        ax.set_xticks(x, [r["label"] for r in rs], rotation=30, ha="right", fontsize=8)
        ax.set_ylim(0, 112)
        ax.set_ylabel("success rate (%)")
        ax.set_title(f"{skill} ({rs[0]['trials']} trials each)", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("single-step success (Fig. 4 style; 95% Wilson intervals)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- markdown

def _md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|").replace("\n", " ") for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _pp(rate: float | None, ci: Sequence[float]) -> str:
    return "-" if rate is None else f"{100 * rate:.1f} [{100 * ci[0]:.0f}–{100 * ci[1]:.0f}]"


def _mh(d: dict[str, Any] | None, fmt: str = "{:.1f}") -> str:
    if not d or d.get("mean") is None:
        return "-"
    h = d.get("ci95_half")
    return fmt.format(d["mean"]) + ("" if h is None or not math.isfinite(h) else " ± " + fmt.format(h))


def _med(d: dict[str, Any] | None, fmt: str = "{:.1f}") -> str:
    return "-" if not d or d.get("median") is None else fmt.format(d["median"])


def _paper_rate(entry: dict[str, float] | None) -> str:
    return "-" if entry is None else f"{entry['success']:.1f} ± {entry['success_ci']:.1f}"


def _commands(res: Results, idxs: Iterable[int]) -> str:
    lines = []
    for i in sorted(set(idxs)):
        s = res.sources[i]
        wall = f", wall time {s.wall_s / 60:.1f} min" if isinstance(s.wall_s, (int, float)) else ""
        what = f"`{s.command}`" if s.command else f"(command not recorded: {s.path}{'; ' + s.note if s.note else ''})"
        lines.append(f"- {what}{wall}")
    return "Produced by:\n\n" + "\n".join(lines) if lines else ""


def _sources_of(res: Results, pred) -> list[int]:
    return [r["_source"] for r in res.records if pred(r)]


def _failure_text(row: dict[str, Any]) -> str:
    o = dict(row["outcomes"])
    parts = []
    if o.get("no_plan"):
        parts.append(f"no plan {o['no_plan']}")
    if o.get("step_missed"):
        parts.append("missed " + ", ".join(f"{k} {v}" for k, v in row["missed_by_skill"].items()))
    if o.get("off_goal"):
        parts.append(f"off goal {o['off_goal']}")
    if o.get("crashed"):
        parts.append(f"crashed {o['crashed']}")
    if row.get("contact_lost_failed"):
        parts.append(f"(palm contact lost in {row['contact_lost_failed']} of them)")
    return "; ".join(parts) or "-"


def _top_modes(row: dict[str, Any], k: int = 2) -> str:
    total = sum(row["failures"].values())
    if not total:
        return "-"
    top = sorted(row["failures"].items(), key=lambda kv: -kv[1])[:k]
    return ", ".join(f"{m} {100 * c / total:.0f} %" for m, c in top)


def build_report(res: Results, out_dir: Path, title: str) -> dict[str, Any]:
    out_dir.mkdir(parents=True, exist_ok=True)
    plots_dir = out_dir / "report-plots"
    plots_dir.mkdir(exist_ok=True)
    rows = summarise(res.records) if res.records else []
    cl = claims(rows, res.single)
    plots: list[str] = []
    md: list[str] = [f"# {title}", "",
                     f"Written by `rpo eval report` on {time.strftime('%Y-%m-%d %H:%M')} from {len(res.sources)} "
                     f"result{'s' if len(res.sources) != 1 else ''} ({len(res.records)} multi-step trials, "
                     f"{len(res.single)} single-step rows). The paper's numbers are from "
                     f"Simeonov et al., CoRL 2020 ({paper.SOURCES['table1']}; {paper.SOURCES['noisy']}). "
                     "Rates are percentages with 95% Wilson intervals in brackets; means carry their 95% t "
                     "half-widths. *Plan found* is the paper's Table 1 metric (a plan within the budget); "
                     "*success* is measured after executing the plan in physics (≤ 3 cm / 20° from the goal).", ""]
    if res.warnings:
        md += ["**Warnings:** " + " ".join(f"{w}." if not w.endswith(".") else w for w in res.warnings), ""]

    md += ["## The paper's claims", ""]
    md += [_md_table(["claim", "verdict", "numbers"], [[c["claim"], f"**{c['verdict']}**", c["numbers"]] for c in cl])]
    md += ["", "Rules: " + " ".join(f"*{c['claim']}*: {c['rule']}." for c in cl), ""]

    def rel(p: Path) -> str:
        plots.append(str(p))
        return f"{plots_dir.name}/{p.name}"

    # ---- Table 1
    base = [r for r in rows if r["shape"] == "cuboid" and not r["noise"]]
    md += ["## Table 1: multi-step planning on cuboids", ""]
    if base:
        t = []
        for r in base:
            role = multistep_role(r)
            pe = paper.TABLE1.get((role, r["skeleton"])) if role else None
            t.append(["→".join(r["skeleton"]), r["sampler"], r["trials"], _pp(r["plan_found_rate"], r["plan_found_ci95"]),
                      _paper_rate(pe), _pp(r["success_rate"], r["success_ci95"]),
                      f"{_med(r['planning_time_s'])} / {_mh(r['planning_time_s'])}",
                      "-" if pe is None else f"{pe['time_s']:.1f} ± {pe['time_s_ci']:.1f}",
                      _mh(r["samples_per_found_plan"], "{:.0f}"),
                      f"{_mh(r['pose_error_cm'], '{:.2f}')} / {_mh(r['pose_error_deg'])}",
                      "-" if pe is None else f"{pe['pose_cm']:g} / {pe['pose_deg']:g}",
                      f"{r['no_flip']['successes']}/{r['no_flip']['trials']}, {r['flip']['successes']}/{r['flip']['trials']}",
                      ", ".join(f"{b:g}" for b in r["budgets_s"])])
        md += [_md_table(["skeleton", "sampler", "n", "plan found %", "paper %", "success %", "time s (median / mean)",
                          "paper time s", "samples / plan", "pose error cm / ° (successes)", "paper cm / °",
                          "success: other / flips", "budget s"], t), ""]
        md += [f"The paper's *Learned* rows are set beside `gat_cvae` (joint mask), its *Hand Designed* ones beside "
               f"`heuristic`; the paper planned with a 5 minute budget on 200 problems per skeleton. Flips (goals on "
               f"the face opposite the start's) are counted apart in the last-but-one column.", ""]
        md += [f"![Table 1]({rel(plot_table1(base, plots_dir / 'table1.png'))})", "",
               f"![planning time]({rel(plot_planning_time(res.records, base, plots_dir / 'planning_time.png'))})", ""]
        md += [_commands(res, _sources_of(res, lambda r: r["shape"] == "cuboid" and not r["noise"])), ""]
    else:
        md += ["Not measured (no multi-step results on cuboids without noise).", ""]

    # ---- noise
    md += ["## Depth noise", ""]
    noisy = [r for r in rows if r["shape"] == "cuboid" and r["noise"]]
    if noisy:
        t = []
        for r in noisy:
            clean = _first(base, skeleton=r["skeleton"], sampler=r["sampler"])
            role = multistep_role(r)
            pn = paper.NOISY.get(r["skeleton"]) if role == "learned" else None
            d = "-" if clean is None else f"{_signed(100 * (r['plan_found_rate'] - clean['plan_found_rate']))} / " \
                                          f"{_signed(100 * (r['success_rate'] - clean['success_rate']))}"
            t.append(["→".join(r["skeleton"]), r["sampler"], r["trials"],
                      "-" if clean is None else _pp(clean["plan_found_rate"], clean["plan_found_ci95"]),
                      _pp(r["plan_found_rate"], r["plan_found_ci95"]), _paper_rate(pn),
                      "-" if clean is None else _pp(clean["success_rate"], clean["success_ci95"]),
                      _pp(r["success_rate"], r["success_ci95"]), d,
                      f"{_med(r['planning_time_s'])} / {_mh(r['planning_time_s'])}"])
        md += [_md_table(["skeleton", "sampler", "n (noise)", "plan found % (no noise)", "plan found % (noise)",
                          "paper % (noise)", "success % (no noise)", "success % (noise)",
                          "change, points (plan / success)", "time s (noise, median / mean)"], t), ""]
        md += ["![noise](" + rel(plot_noise([r for r in rows if r["shape"] == "cuboid"], plots_dir / "noise.png")) + ")", ""]
        md += [_commands(res, _sources_of(res, lambda r: r["shape"] == "cuboid")), ""]
    else:
        md += ["Not measured (no multi-step results with `--noise`).", ""]

    # ---- shapes
    md += ["## Shapes: cylinders and bottles", ""]
    other = [r for r in rows if r["shape"] != "cuboid"]
    if other:
        t = [[r["shape"] + (" (noise)" if r["noise"] else ""), "→".join(r["skeleton"]), " → ".join(r["skills"]),
              r["sampler"], r["trials"], _pp(r["plan_found_rate"], r["plan_found_ci95"]),
              _pp(r["success_rate"], r["success_ci95"]), f"{_med(r['planning_time_s'])} / {_mh(r['planning_time_s'])}",
              _failure_text(r), _top_modes(r)] for r in other]
        md += [_md_table(["shape", "skeleton", "skills", "sampler", "n", "plan found %", "success %",
                          "time s (median / mean)", "failed trials", "rejected samples (top modes)"], t), ""]
        md += ["A cylinder's pulls are of it standing (P→G lays it down, G→P stands it up; P→G→P is not run: one of its "
               "pulls would be of a lying cylinder, which rolls under the palm); a bottle stays upright, its G is a "
               "pick-place. *Failed trials*: no plan within the budget, a step that missed its subgoal in execution "
               "(by skill), or a plan executed to the end that left the object off the goal; and in how many "
               "of the failed trials a palm lost its contact with the object during an executed step.", ""]
        md += ["![shapes](" + rel(plot_shapes(base + other, plots_dir / "shapes.png")) + ")", ""]
        md += [_commands(res, _sources_of(res, lambda r: r["shape"] != "cuboid")), ""]
    else:
        md += ["Not measured (no multi-step results with `--shapes cylinder,bottle`).", ""]

    # ---- failure modes
    md += ["## Failure modes by skill", ""]
    if rows:
        t = []
        for r in rows:
            for st in r["failures_by_step"]:
                tot = sum(st.get(m, 0) for m in MODES)
                t.append([r["shape"] + (" (noise)" if r["noise"] else ""), "→".join(r["skeleton"]), r["sampler"],
                          f"{st['step'] + 1}: {st['skill']}", st.get("samples", "-"), tot,
                          *[st.get(m, 0) for m in MODES], st.get("missed_in_execution", 0)])
        md += [_md_table(["shape", "skeleton", "sampler", "step", "samples", "rejected", *MODES,
                          "missed in execution"], t), ""]
        md += ["Rejected samples are counted per skeleton step (the planner's progress reports; a replan during "
               "execution is not counted); *missed in execution*: trials whose execution stopped at that skill (it "
               "missed its subgoal and no replan recovered).", ""]
        md += ["![failures](" + rel(plot_failures(rows, plots_dir / "failures.png")) + ")", ""]
        pgp = [r for r in base if r["skeleton"] == "PGP" and multistep_role(r)]
        if pgp:
            t = []
            for r in pgp:
                role = multistep_role(r)
                pf, ps = paper.FAILURES[role], paper.SAMPLES[role]
                t.append([r["sampler"], r["trials"],
                          *[f"{100 * r['failure_trials_rate'].get(m, 0):.1f} ({pf[m]:g})" for m in
                            ("colliding_start", "colliding_goal", "infeasible_path", "precondition")],
                          f"{_mh(r['samples_all'], '{:.0f}')} ({ps['all']:g})",
                          f"{_mh(r['samples_per_found_plan'], '{:.0f}')} ({ps['found']:g})",
                          f"{_mh(r['samples_per_failed_search'], '{:.0f}')} ({ps['failed']:g})"])
            md += ["P→G→P on cuboids beside the paper's appendix tables (in parentheses; "
                   f"{paper.SOURCES['failures']}; {paper.SOURCES['samples']}): % of trials in which a failure mode "
                   "occurred, and samples drawn per trial.", "",
                   _md_table(["sampler", "n", "colliding start %", "colliding goal %", "path infeasible %",
                              "precondition %", "samples (all)", "samples (found)", "samples (failed)"], t), ""]
        md += [_commands(res, [r["_source"] for r in res.records]), ""]
    else:
        md += ["Not measured (no multi-step results).", ""]

    # ---- single step
    md += ["## Single-step ablations (Fig. 4)", ""]
    if res.single:
        t = [[r["skill"], r["label"], r["trials"], _pp(r["success_rate"], r["success_ci95"]),
              "-" if r.get("feasible_rate") is None else f"{100 * r['feasible_rate']:.1f}",
              "-" if r.get("contact_kept_rate") is None else f"{100 * r['contact_kept_rate']:.1f}",
              "-" if r.get("mean_error_cm") is None else f"{r['mean_error_cm']:.2f}",
              "-" if r.get("mean_error_deg") is None else f"{r['mean_error_deg']:.1f}"] for r in res.single]
        md += [_md_table(["skill", "sampler", "n", "success %", "feasible ≤15 %", "contact kept %", "error cm",
                          "error °"], t), ""]
        md += [f"The paper gives Fig. 4 as bars without numbers ({paper.SOURCES['fig4']}); its orderings are checked "
               "in the claims above.", ""]
        md += ["![Fig. 4](" + rel(plot_fig4(res.single, plots_dir / "fig4.png")) + ")", ""]
        md += [_commands(res, [r["_source"] for r in res.single]), ""]
    else:
        md += ["Not measured (no `rpo eval single-step` results given).", ""]

    md += ["## Results read", ""]
    md += [_md_table(["result", "kind", "trials", "command", "wall time min"],
                     [[s.path, s.kind, s.trials, f"`{s.command}`" if s.command else (s.note or "not recorded"),
                       "-" if not isinstance(s.wall_s, (int, float)) else f"{s.wall_s / 60:.1f}"] for s in res.sources]),
           ""]
    report = out_dir / "REPORT.md"
    report.write_text("\n".join(md))
    from .single_step import _jsonable

    (out_dir / "report.json").write_text(json.dumps(_jsonable({
        "claims": cl, "multistep": rows, "single_step": [{k: v for k, v in r.items() if k != "_source"} for r in res.single],
        "sources": [s.__dict__ for s in res.sources], "warnings": res.warnings}), indent=2) + "\n")
    return {"report": str(report), "plots": plots, "claims": cl, "rows": rows, "warnings": res.warnings,
            "trials": len(res.records), "single_step_rows": len(res.single)}


def report_command(results: Iterable[str | Path], out_dir: str | Path | None = None,
                   title: str = "rpo: the paper's experiments, re-measured") -> dict[str, Any]:
    """``rpo eval report``: read and merge ``results``, write ``REPORT.md``, its plots and
    ``report.json`` into ``out_dir`` (default ``runs/report-<time>/``)."""
    res = load_results(results)
    out = Path(out_dir) if out_dir is not None else Path("runs") / f"report-{time.strftime('%Y%m%d-%H%M%S')}"
    if out.exists() and not out.is_dir():
        raise RpoError(f"--out {out} is a file, not a folder")
    try:
        return build_report(res, out, title)
    except OSError as exc:
        raise RpoError(f"--out {out}: cannot write the report ({exc.strerror or exc})") from None
