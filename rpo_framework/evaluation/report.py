"""``rpo eval report``: one Markdown report, with plots, from evaluation results.

Reads the folders (or their files) of ``rpo eval multistep`` (``summary.json`` with
``trials.json``, or a ``trials.json`` / ``trials.csv`` / ``trials.jsonl`` alone) and of
``rpo eval single-step`` (its folder or ``summary.json``). Multi-step trials of several
results (runs split by seed ranges, by sampler, noise or shape) are merged: one trial
per ``(shape, skeleton, sampler, seed, noise)`` (:data:`~rpo_framework.evaluation.
multistep_records.KEY_FIELDS`), the first given wins; duplicates, and duplicates that
disagree, are counted in the report's warnings. Single-step rows are kept per (skill,
sampler label), the first given winning likewise.

The report (``REPORT.md``, plots in ``report-plots/``, the numbers in ``report.json``)
has: Table 1 beside the paper's (cuboids, no noise); the noise table; the shape table;
failure modes by skill (and the paper's failure and samples tables); the single-step
table and Fig. 4-style bar charts; and one line per claim of the paper, *holds*, *does
not hold* or *not measured*, with its numbers (:func:`~rpo_framework.evaluation.
report_claims.claims`). Each table names the commands that produced its data, as the
results recorded them.

This module writes the Markdown and holds the command; the results are read and merged
in :mod:`~rpo_framework.evaluation.report_results`, the claims checked in
:mod:`~rpo_framework.evaluation.report_claims`, the plots drawn in
:mod:`~rpo_framework.evaluation.report_plots`.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

from ..errors import RpoError
from . import paper
from .multistep_records import MODES
from .multistep_summary import summarise
from .single_step import _pct
from .report_claims import _first, _signed, claims, multistep_role
from .report_plots import plot_failures, plot_fig4, plot_noise, plot_planning_time, plot_shapes, plot_table1
from .report_results import Results, load_results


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
                      _pct(r.get("success_no_retry_rate")),
                      f"{_med(r['planning_time_s'])} / {_mh(r['planning_time_s'])}",
                      "-" if pe is None else f"{pe['time_s']:.1f} ± {pe['time_s_ci']:.1f}",
                      _mh(r["samples_per_found_plan"], "{:.0f}"),
                      f"{_mh(r['pose_error_cm'], '{:.2f}')} / {_mh(r['pose_error_deg'])}",
                      "-" if pe is None else f"{pe['pose_cm']:g} / {pe['pose_deg']:g}",
                      f"{r['no_flip']['successes']}/{r['no_flip']['trials']}, {r['flip']['successes']}/{r['flip']['trials']}",
                      ", ".join(f"{b:g}" for b in r["budgets_s"])])
        md += [_md_table(["skeleton", "sampler", "n", "plan found %", "paper %", "success %", "no retry %",
                          "time s (median / mean)",
                          "paper time s", "samples / plan", "pose error cm / ° (successes)", "paper cm / °",
                          "success: other / flips", "budget s"], t), ""]
        md += ["The paper's *Learned* rows are set beside `gat_cvae` (joint mask), its *Hand Designed* ones beside "
               "`heuristic`; the paper planned with a 5 minute budget on 200 problems per skeleton. Flips (goals on "
               "the face opposite the start's) are counted apart in the last-but-one column. *Success* is after "
               "execution, within 3 cm / 20° of the goal, with the execution's replans (at most 3: the rest of the "
               "plan anew when the object is off it, a missed step tried again); *no retry* counts the successes "
               "that tried no missed step again. *Samples* are counted as Algorithm 1 draws them, one at a time "
               "(records from before 2026-12-25 counted the whole last batch of the pass that found the plan); "
               "on the last step but one the planner may draw more proposals than it keeps "
               "(`planner.dead_end_oversample`: those from which the last skill can reach a goal pose come first; "
               "`proposals` in the trial records).", ""]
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
                      _pp(r["success_rate"], r["success_ci95"]),
                      ("-" if clean is None else _pct(clean.get("success_no_retry_rate"))) + " / "
                      + _pct(r.get("success_no_retry_rate")), d,
                      f"{_med(r['planning_time_s'])} / {_mh(r['planning_time_s'])}"])
        md += [_md_table(["skeleton", "sampler", "n (noise)", "plan found % (no noise)", "plan found % (noise)",
                          "paper % (noise)", "success % (no noise)", "success % (noise)",
                          "no retry % (no noise / noise)", "change, points (plan / success)", "time s (noise, median / mean)"], t), ""]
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
