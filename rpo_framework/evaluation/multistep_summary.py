"""Summarising the trials of ``rpo eval multistep``: one row per (shape, noise, skeleton,
sampler) (:func:`summarise`) and the terminal's rich tables of those rows
(:func:`summary_tables`).
"""

from __future__ import annotations

import math
import statistics
from collections import Counter
from typing import Any, Iterable, Sequence

from ..trial import SUCCESS_CM, SUCCESS_DEG
from .multistep_records import MODES, OUTCOMES
from .problems import SHAPES, SKELETONS
from .single_step import _pct
from .stats import mean_ci, wilson_interval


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
    first = sum(bool(r["success"]) and not int(r.get("retries") or 0) for r in rs)
    found = sum(bool(r["plan_found"]) for r in rs)
    return {"trials": n, "successes": ok, "success_rate": _rate(ok, n), "success_ci95": list(wilson_interval(ok, n)),
            "successes_no_retry": first, "success_no_retry_rate": _rate(first, n),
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
            # what the samplers returned, more than the samples where the planner oversamples
            # the last step but one (planner.dead_end_oversample); 0 in records that predate it
            "proposals_per_found_plan": _mean_half(int(r.get("proposals") or 0) for r in found),
            "dead_ends_per_found_plan": _mean_half(int(r.get("dead_ends") or 0) for r in found),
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
                           f"rate; no retry: success with no missed step tried again; [95% Wilson]; time "
                           f"(median/mean) and samples over found plans; flips (goals on the opposite face) "
                           f"counted apart: successes/trials"),
                  caption_justify="left")
        for col in ("skel.", "sampler", "n", "success %", "no retry %", "plan %", "time s", "samples", "flips"):
            t.add_column(col, justify="left" if col in ("skel.", "sampler") else "right", no_wrap=True)
        for r in rs:
            t.add_row("→".join(r["skeleton"]), r["sampler"], str(r["trials"]),
                      f"{_pct(r['success_rate'])} [{_ci(r['success_ci95'])}]", _pct(r["success_no_retry_rate"]),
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
