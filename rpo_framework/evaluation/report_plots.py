"""The PNG plots of ``rpo eval report`` (matplotlib, Agg): Table 1, planning time, depth
noise, shapes, failure modes by skeleton step and Fig. 4-style single-step bars.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

from . import paper
from .multistep_records import MODES
from .problems import SKELETONS
from .report_claims import _first, multistep_role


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
