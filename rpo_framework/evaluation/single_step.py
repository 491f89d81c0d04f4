"""``rpo eval single-step``: the paper's single-step evaluation of skill samplers.

Protocol (paper, "Performance Evaluation on Single-Step Manipulation Tasks", Figure 4):
``objects`` (19) novel cuboids, sides uniform in
:data:`~rpo_framework.evaluation.problems.SIZE_RANGE` from a random stream distinct from
the training objects' (:func:`~rpo_framework.evaluation.problems.novel_cuboid`), each in
``poses`` (6) random stable start poses: a random face down, a random yaw, a position in
the skill's start region (``rpo datagen``'s: only the objects are new). For
each trial and sampler the scene is built fresh and observed; the sampler proposes
``attempts`` (15) parameter sets in one batched call; they are checked in order with the
skill's FeasibleMotion and the first feasible one is executed in physics. A trial
**succeeds** when a feasible sample was found within the attempts *and* the executed
motion moved the object within 3 cm / 20 deg of the *sampled* subgoal ``T_o``.

Reported per sampler: success rate with a 95% Wilson interval, mean position and
orientation error over executed trials, the contact-kept rate over executed trials and the
feasible-within-``attempts`` rate over all trials (the paper's appendix breakdown).

Every random draw of trial ``(object i, pose j)`` comes from streams keyed by
``(seed, i, j)`` alone, and each trial runs in its own fresh scene with fresh plugin
instances, so results do not depend on the number of worker processes, on the order the
trials finish, or on which other samplers are evaluated in the same run; ``--objects 3``
evaluates the first three cuboids of ``--objects 19``.

Samplers are named directly (``--sampler heuristic,oracle``) or through *ablation files*
(``tasks/ablations/*.yaml``, see :func:`load_ablation`), and ``--set`` overrides their
settings (see :func:`apply_setting_overrides`).
"""

from __future__ import annotations

import csv
import json
import math
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..geometry import FACE_DOWN_RPY
from ..errors import RpoError
from ..pools import stop_pool
from ..trial import SUCCESS_CM, SUCCESS_DEG, TrialResult
from .problems import SINGLE_STEP_STREAM, SIZE_RANGE, novel_cuboid
from .stats import wilson_interval

#: The paper's protocol.
OBJECTS, POSES, ATTEMPTS = 19, 6, 15
#: Keys an ablation file may have.
ABLATION_KEYS = {"label", "sampler", "settings", "description"}

#: Per-trial CSV columns, in order.
CSV_FIELDS = ["sampler", "sampler_name", "settings", "skill", "object", "pose", "trial_seed", "size_x", "size_y",
              "size_z", "start_x", "start_y", "start_yaw_deg", "face", "proposals", "attempts", "feasible",
              "executed", "success", "error_cm", "error_deg", "contact_kept", "reason", "failures", "sample_s",
              "check_s", "exec_s", "wall_s", "error"]
#: Columns that measure time, not outcome (they differ between otherwise identical runs).
TIMING_FIELDS = ("sample_s", "check_s", "exec_s", "wall_s")


# ------------------------------------------------------------------------------ samplers

@dataclass
class SamplerSpec:
    """One row of the table: a sampler plugin with its settings.

    ``key`` is what the user named (the plugin name for ``--sampler``, the file's stem for
    ``--ablation``); ``--set KEY.setting=value`` targets it."""

    label: str
    sampler: str
    settings: dict[str, Any] = field(default_factory=dict)
    key: str = ""
    source: str = ""
    description: str = ""


def load_ablation(path: str | Path) -> SamplerSpec:
    """Read an ablation file: a YAML mapping ``{sampler: NAME, settings: {...}, label: TEXT,
    description: TEXT}`` (only ``sampler`` is required; ``label`` defaults to the file's stem)."""
    import yaml

    from ..yaml_input import read_text_file, safe_load_yaml

    path = Path(path)
    text = read_text_file(path, "ablation file")  # bounded UTF-8: one message for anything else
    try:
        data = safe_load_yaml(text)
    except yaml.YAMLError as exc:
        raise RpoError(f"ablation file {path}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise RpoError(f"ablation file {path}: expected a mapping with 'sampler' and 'settings'")
    problems = []
    unknown = sorted(set(map(str, data)) - ABLATION_KEYS)
    if unknown:
        problems.append(f"unknown keys {unknown}; allowed: {sorted(ABLATION_KEYS)}")
    sampler = data.get("sampler")
    if not isinstance(sampler, str) or not sampler.strip():
        problems.append("'sampler' must name a sampler plugin (e.g. gat_cvae)")
    settings = data.get("settings") or {}
    if not isinstance(settings, dict):
        problems.append("'settings' must be a mapping of setting -> value")
    label = data.get("label", path.stem)
    if not isinstance(label, str) or not label.strip():
        problems.append("'label' must be a non-empty string")
    if problems:
        raise RpoError(f"ablation file {path}: invalid", problems)
    return SamplerSpec(label=label.strip(), sampler=sampler.strip(), settings=dict(settings), key=path.stem,
                       source=str(path), description=str(data.get("description") or ""))


def _split_list(values: Iterable[str] | None) -> list[str]:
    return [v.strip() for item in (values or []) for v in str(item).split(",") if v.strip()]


def apply_setting_overrides(specs: list[SamplerSpec], overrides: Iterable[str]) -> list[SamplerSpec]:
    """``--set`` on sampler settings: ``key=value`` sets ``key`` for every sampler of the run;
    ``KEY.key=value``, where ``KEY`` is a sampler's name or an ablation file's stem, only for
    those. Keys are dotted paths into the settings (``checkpoints.pull_right=DIR``); values
    are parsed as YAML, as in the other commands' ``--set``."""
    from ..yaml_input import apply_overrides

    selectors = {s.key for s in specs} | {s.sampler for s in specs}
    for item in overrides or ():
        if "=" not in item:
            raise RpoError(f"--set {item!r}: expected dotted.key=value")
        key, _, value = item.partition("=")
        key = key.strip()
        head, dot, rest = key.partition(".")
        if dot and head in selectors:
            targets, path = [s for s in specs if head in (s.key, s.sampler)], rest
        else:
            targets, path = specs, key
        if not path:
            raise RpoError(f"--set {item!r}: no setting named")
        for s in targets:
            try:
                s.settings = apply_overrides(s.settings, [f"{path}={value}"])
            except RpoError as exc:
                raise RpoError(f"--set {item!r} for sampler {s.label!r}: {exc}") from None
    return specs


def resolve_samplers(samplers: Iterable[str] | None, ablations: Iterable[str] | None, overrides: Iterable[str] = (),
                     registry: Any = None) -> list[SamplerSpec]:
    """The run's samplers: ``--sampler`` names and ``--ablation`` files (each comma-separated
    or repeated), then ``--set``; every one is checked by creating it once (unknown name or
    setting: :class:`RpoError`)."""
    from ..registry import get_registry

    reg = registry or get_registry()
    specs = [SamplerSpec(label=n, sampler=n, key=n, source="--sampler") for n in _split_list(samplers)]
    specs += [load_ablation(p) for p in _split_list(ablations)]
    if not specs:
        raise RpoError("name at least one sampler: --sampler NAME[,NAME...] or --ablation FILE[,FILE...]")
    apply_setting_overrides(specs, overrides)
    seen: dict[str, int] = {}
    for s in specs:
        reg.get("sampler", s.sampler)  # unknown name: lists the known ones
        try:
            reg.create("sampler", s.sampler, **s.settings)
        except RpoError as exc:
            raise RpoError(f"sampler {s.label!r} ({s.source}): {exc}") from None
        if s.source == "--sampler" and s.settings.get("variant"):
            s.label = f"{s.sampler}:{s.settings['variant']}"
        seen[s.label] = seen.get(s.label, 0) + 1
        if seen[s.label] > 1:
            s.label = f"{s.label}#{seen[s.label]}"
    return specs


# ------------------------------------------------------------------------------ problems

@dataclass
class TrialProblem:
    """Cuboid ``object`` in start pose ``pose`` (both indices) with its seeds."""

    object: int
    pose: int
    size: list[float]
    start: dict[str, Any]
    backend_seed: int
    sampler_seed: list[int]


def start_region(skill: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """Where start poses of ``skill`` are drawn: ``rpo datagen``'s region for that skill
    (the training distribution), pull_right's for skills it does not know."""
    from ..datagen.generate import START_REGIONS

    return START_REGIONS.get(skill, START_REGIONS["pull_right"])


def problems(skill: str, objects: int = OBJECTS, poses: int = POSES, seed: int = 0) -> list[TrialProblem]:
    """The ``objects`` x ``poses`` trials of the benchmark, object-major. Start poses follow
    the training data's distribution for the skill (:func:`start_region`, a random face
    down, a uniform yaw); only the objects are new."""
    (x0, x1), (y0, y1) = start_region(skill)
    out = []
    for i in range(objects):
        size = novel_cuboid(seed, i)
        for j in range(poses):
            rng = np.random.default_rng([SINGLE_STEP_STREAM, int(seed), i, 1, j])
            xy = [float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))]
            yaw = float(rng.uniform(-180, 180))
            face = list(FACE_DOWN_RPY[int(rng.integers(6))])
            start = {"surface": "table", "xy": xy, "yaw_deg": yaw, "rpy_deg": face}
            out.append(TrialProblem(object=i, pose=j, size=size, start=start,
                                    backend_seed=int(rng.integers(0, 2**31 - 1)),
                                    sampler_seed=[SINGLE_STEP_STREAM, int(seed), i, 2, j]))
    return out


# -------------------------------------------------------------------------------- trials

@dataclass
class TrialJob:
    index: int
    skill: str
    spec: SamplerSpec
    problem: TrialProblem
    attempts: int = ATTEMPTS
    backend: str = "pybullet"
    success_cm: float = SUCCESS_CM
    success_deg: float = SUCCESS_DEG


def run_trial(job: TrialJob) -> dict[str, Any]:
    """One trial in a fresh scene with fresh plugins; returns its CSV record (see
    :data:`CSV_FIELDS`). An :class:`RpoError` (e.g. a learned sampler without a trained
    model) is returned under ``"fatal"``; any other exception under ``"error"`` (the trial
    counts as a failure)."""
    from ..registry import get_registry
    from ..trial import attempt, single_skill_task, skill_scene

    p, spec = job.problem, job.spec
    rec: dict[str, Any] = {
        "sampler": spec.label, "sampler_name": spec.sampler, "settings": json.dumps(spec.settings, sort_keys=True),
        "skill": job.skill, "object": p.object, "pose": p.pose, "trial_seed": p.backend_seed,
        "size_x": p.size[0], "size_y": p.size[1], "size_z": p.size[2],
        "start_x": round(p.start["xy"][0], 5), "start_y": round(p.start["xy"][1], 5),
        "start_yaw_deg": round(p.start["yaw_deg"], 3), "face": FACE_DOWN_RPY.index(tuple(p.start["rpy_deg"])),
        "proposals": 0, "attempts": 0, "feasible": False, "executed": False, "success": False,
        "error_cm": float("nan"), "error_deg": float("nan"), "contact_kept": False, "reason": "",
        "failures": "{}", "sample_s": 0.0, "check_s": 0.0, "exec_s": 0.0, "wall_s": 0.0, "error": ""}
    t0 = time.perf_counter()
    trial, finished = TrialResult(requested=job.attempts), False
    try:
        reg = get_registry()
        skill = reg.create("skill", job.skill)
        sampler = reg.create("sampler", spec.sampler, **spec.settings)
        task = single_skill_task(job.skill, p.size, p.start, name=f"single-step-{job.skill}-{p.object}-{p.pose}",
                                 backend=job.backend, sampler=spec.sampler)
        with skill_scene(task, seed=p.backend_seed, registry=reg, root_id=job.index + 1) as scene:
            rng = np.random.default_rng(p.sampler_seed)
            attempt(skill, sampler, scene.cloud, scene.backend, scene.context(rng), job.attempts, result=trial)
            finished = True
    except RpoError as exc:
        rec["fatal"] = str(exc)
    except Exception as exc:  # a crashed trial is a failed trial, with its reason kept
        rec["error"] = f"{type(exc).__name__}: {exc}"
    failures = _record_trial(rec, trial, job, finished)
    if rec["error"]:
        rec["success"] = False
    rec["failures"] = json.dumps(dict(sorted(failures.items())))
    for k in ("error_cm", "error_deg"):
        rec[k] = round(float(rec[k]), 4) if math.isfinite(rec[k]) else float("nan")
    for k in TIMING_FIELDS:
        rec[k] = round(float(rec[k]), 4)
    rec["wall_s"] = round(time.perf_counter() - t0, 3)
    return rec


def _record_trial(rec: dict[str, Any], trial: TrialResult, job: TrialJob, finished: bool) -> dict[str, int]:
    """Fill ``rec`` with what ``trial`` did (as far as it got when ``finished`` is false);
    returns the rejected proposals by failure mode."""
    failures: dict[str, int] = {}
    if trial.sampled:
        rec.update(sample_s=trial.sample_seconds, proposals=len(trial.proposals), attempts=job.attempts)
        if trial.missing:
            failures["no_sample"] = trial.missing
    failures.update(trial.failures)
    rec["check_s"] = trial.check_seconds
    if trial.feasible:
        rec.update(feasible=True, attempts=trial.feasible[0].index + 1)
    ex = trial.execution
    if ex is not None:
        cm, deg = ex.error
        rec.update(exec_s=ex.seconds, executed=True, error_cm=cm, error_deg=deg,
                   contact_kept=bool(ex.result.contact_kept), success=ex.reached(job.success_cm, job.success_deg),
                   reason=ex.result.reason)
        if not rec["success"] and not rec["reason"]:
            rec["reason"] = f"pose error {cm:.1f} cm / {deg:.1f} deg"
    elif finished:
        rec["reason"] = f"no feasible sample in {job.attempts} attempts"
    return failures


def run_single_step(skill: str, specs: Sequence[SamplerSpec], *, objects: int = OBJECTS, poses: int = POSES,
                    attempts: int = ATTEMPTS, seed: int = 0, workers: int = 2, backend: str = "pybullet",
                    on_trial: Callable[[dict[str, Any], int, int], None] | None = None) -> list[dict[str, Any]]:
    """Run every trial of every sampler; records sorted by (sampler, object, pose).

    ``workers`` > 1 uses that many processes (spawn context). ``on_trial(record, done,
    total)`` is called as trials finish. The first :class:`RpoError` a trial meets stops
    the run and is raised (trials not yet started are cancelled)."""
    from ..registry import get_registry

    for name, v in (("objects", objects), ("poses", poses), ("attempts", attempts), ("workers", workers)):
        if int(v) < 1:
            raise RpoError(f"--{name} must be at least 1, got {v}")
    get_registry().get("skill", skill)  # unknown skill: lists the known ones
    probs = problems(skill, objects, poses, seed)
    # interleaved (problem-major), so every sampler's first trial runs early: a sampler that
    # cannot run at all (no trained model) stops the run at once
    jobs = [TrialJob(index=k, skill=skill, spec=spec, problem=p, attempts=attempts, backend=backend)
            for k, p in enumerate(probs) for spec in specs]
    order = {s.label: n for n, s in enumerate(specs)}
    total, records = len(jobs), []

    def take(rec: dict[str, Any]) -> None:
        if "fatal" in rec:
            raise RpoError(f"sampler {rec['sampler']!r} on skill {skill!r}: {rec['fatal']}")
        records.append(rec)
        if on_trial:
            on_trial(rec, len(records), total)

    run_pool(run_trial, jobs, workers, take)
    records.sort(key=lambda r: (order[r["sampler"]], r["object"], r["pose"]))
    return records


# ------------------------------------------------------------------------------- summary

def _mean(values: list[float]) -> float | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return sum(vals) / len(vals) if vals else None


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


def summarise(records: Sequence[dict[str, Any]], specs: Sequence[SamplerSpec]) -> list[dict[str, Any]]:
    """Per sampler: trials, successes, success rate with its 95% Wilson interval, feasible
    rate (all trials), contact-kept rate and mean errors (executed trials), mean attempts to
    the first feasible sample, infeasibility counts by mode, and crashed trials."""
    rows = []
    for s in specs:
        rs = [r for r in records if r["sampler"] == s.label]
        n = len(rs)
        ok = sum(bool(r["success"]) for r in rs)
        feas = [r for r in rs if r["feasible"]]
        ex = [r for r in rs if r["executed"]]
        lo, hi = wilson_interval(ok, n)
        modes: dict[str, int] = {}
        for r in rs:
            for k, v in json.loads(r["failures"]).items():
                modes[k] = modes.get(k, 0) + int(v)
        rows.append({
            "label": s.label, "sampler": s.sampler, "settings": dict(s.settings), "source": s.source,
            "trials": n, "successes": ok, "success_rate": _rate(ok, n), "success_ci95": [lo, hi],
            "feasible": len(feas), "feasible_rate": _rate(len(feas), n),
            "executed": len(ex), "contact_kept_rate": _rate(sum(bool(r["contact_kept"]) for r in ex), len(ex)),
            "mean_error_cm": _mean([r["error_cm"] for r in ex]), "mean_error_deg": _mean([r["error_deg"] for r in ex]),
            "mean_attempts_to_feasible": _mean([r["attempts"] for r in feas]),
            "infeasible_modes": dict(sorted(modes.items())), "crashed": sum(bool(r["error"]) for r in rs),
        })
    return rows


def summary_dict(skill: str, rows: list[dict[str, Any]], *, objects: int, poses: int, attempts: int, seed: int,
                 backend: str, wall_s: float | None = None, files: dict[str, str] | None = None) -> dict[str, Any]:
    """The ``--json`` document (also written as ``summary.json``)."""
    return {"skill": skill,
            "protocol": {"objects": objects, "poses": poses, "trials_per_sampler": objects * poses,
                         "attempts": attempts, "success_cm": SUCCESS_CM, "success_deg": SUCCESS_DEG, "seed": seed,
                         "size_range_m": list(SIZE_RANGE), "backend": backend},
            "samplers": rows, "wall_s": None if wall_s is None else round(wall_s, 1), "files": dict(files or {})}


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f}"


def summary_table(skill: str, rows: list[dict[str, Any]], trials: int, attempts: int):
    """A rich table of :func:`summarise`'s rows (settings and crash counts as its caption)."""
    from rich import box
    from rich.table import Table

    t = Table(title=f"Single-step {skill}: {trials} trials per sampler", title_justify="left", box=box.SIMPLE_HEAD,
              pad_edge=False, collapse_padding=True,
              caption=f"success: a feasible sample within {attempts} attempts that moved the object within "
                      f"{SUCCESS_CM:g} cm / {SUCCESS_DEG:g}° of the sampled subgoal; errors and contact over "
                      f"executed trials", caption_justify="left")
    t.add_column("sampler", no_wrap=True)
    for col in ("success\n%", "95% CI\n%", "error\ncm", "error\n°", "contact\nkept %", f"feasible\n≤{attempts} %",
                "tries"):
        t.add_column(col, justify="right", no_wrap=True)
    notes = []
    for r in rows:
        lo, hi = r["success_ci95"]
        t.add_row(r["label"], _pct(r["success_rate"]),
                  f"{100 * lo:.0f}–{100 * hi:.0f}",
                  "-" if r["mean_error_cm"] is None else f"{r['mean_error_cm']:.2f}",
                  "-" if r["mean_error_deg"] is None else f"{r['mean_error_deg']:.1f}",
                  _pct(r["contact_kept_rate"]), _pct(r["feasible_rate"]),
                  "-" if r["mean_attempts_to_feasible"] is None else f"{r['mean_attempts_to_feasible']:.1f}")
        if r["settings"]:
            notes.append(f"{r['label']}: " + ", ".join(f"{k}={v}" for k, v in r["settings"].items()))
        if r["crashed"]:
            notes.append(f"{r['label']}: {r['crashed']} trials raised errors (counted as failures)")
    if notes:
        t.caption += "\n" + "\n".join(notes)
    return t


# --------------------------------------------------------------------------------- files

def write_csv(records: Sequence[dict[str, Any]], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(records)
    return path


def plot(skill: str, rows: list[dict[str, Any]], success_png: str | Path, breakdown_png: str | Path,
         attempts: int = ATTEMPTS) -> tuple[Path, Path]:
    """Bar charts: the success rate per sampler with its 95% interval (the paper's Figure 4,
    one panel for this skill) and the breakdown of its appendix Figure 8 (position and
    orientation error, contact kept, feasible within ``attempts``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [r["label"] for r in rows]
    colors = [plt.get_cmap("tab10")(i % 10) for i in range(len(rows))]
    x = np.arange(len(rows))
    width = max(5.0, 1.1 * len(rows) + 2.0)

    def bars(ax, values, title, ylabel, err=None, percent=False):
        vals = [np.nan if v is None else (100 * v if percent else v) for v in values]
        ax.bar(x, vals, color=colors, yerr=err, capsize=4, edgecolor="black", linewidth=0.5)
        ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
        if percent:
            ax.set_ylim(0, 112)
        ax.grid(axis="y", alpha=0.3)

    success_png, breakdown_png = Path(success_png), Path(breakdown_png)
    fig, ax = plt.subplots(figsize=(width, 4.0))
    rates = [r["success_rate"] for r in rows]
    err = np.array([[100 * ((r["success_rate"] or 0) - r["success_ci95"][0]) for r in rows],
                    [100 * (r["success_ci95"][1] - (r["success_rate"] or 0)) for r in rows]]).clip(min=0.0)
    bars(ax, rates, f"{skill}: single-step success\n({rows[0]['trials'] if rows else 0} trials each, 95% Wilson interval)",
         "success rate (%)", err=err, percent=True)
    for xi, r in zip(x, rows):
        if r["success_rate"] is not None:
            ax.text(xi, 100 * r["success_ci95"][1] + 1.5, f"{100 * r['success_rate']:.0f}", ha="center", fontsize=8)
    fig.tight_layout()
    fig.savefig(success_png, dpi=120)
    plt.close(fig)

    fig, axs = plt.subplots(1, 4, figsize=(4 * max(2.6, 0.7 * len(rows) + 1.2), 3.8))
    bars(axs[0], [r["mean_error_cm"] for r in rows], "position error (executed)", "cm")
    bars(axs[1], [r["mean_error_deg"] for r in rows], "orientation error (executed)", "deg")
    bars(axs[2], [r["contact_kept_rate"] for r in rows], "contact kept (executed)", "%", percent=True)
    bars(axs[3], [r["feasible_rate"] for r in rows], f"feasible within {attempts}", "%", percent=True)
    fig.suptitle(f"{skill}: single-step breakdown", fontsize=11)
    fig.tight_layout()
    fig.savefig(breakdown_png, dpi=110)
    plt.close(fig)
    return success_png, breakdown_png


def write_outputs(skill: str, records: list[dict[str, Any]], rows: list[dict[str, Any]], out_dir: str | Path,
                  summary: dict[str, Any], attempts: int = ATTEMPTS) -> dict[str, str]:
    """``trials.csv``, ``summary.json``, ``success.png`` and ``breakdown.png`` in ``out_dir``;
    returns their paths (also recorded in ``summary["files"]``)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {"csv": str(write_csv(records, out_dir / "trials.csv"))}
    s, b = plot(skill, rows, out_dir / "success.png", out_dir / "breakdown.png", attempts=attempts)
    files.update(success_png=str(s), breakdown_png=str(b), summary_json=str(out_dir / "summary.json"))
    summary["files"] = files
    (out_dir / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    return files


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return _jsonable(obj.item())
    return obj


def to_json(summary: dict[str, Any]) -> str:
    """``summary`` as JSON text (NaN as null)."""
    return json.dumps(_jsonable(summary), indent=2)


# ------------------------------------------------------------------------------- command

def single_step_command(skill: str, samplers: Iterable[str] | None = None, ablations: Iterable[str] | None = None,
                        overrides: Iterable[str] = (), *, objects: int = OBJECTS, poses: int = POSES,
                        attempts: int = ATTEMPTS, seed: int = 0, workers: int = 2, backend: str = "pybullet",
                        out_dir: str | Path | None = None, console: Any = None,
                        command: str | None = None) -> dict[str, Any]:
    """``rpo eval single-step``: check the options, run (with a rich progress bar on
    ``console`` when given), write the files; returns the summary (:func:`summary_dict`)
    with ``rows`` for :func:`summary_table`. ``command`` (the command line) is recorded
    in the summary, for ``rpo eval report``."""
    from ..registry import get_registry

    reg = get_registry()
    reg.get("skill", skill)  # unknown skill: one message listing the known ones
    reg.get("backend", backend)
    specs = resolve_samplers(samplers, ablations, overrides, registry=reg)
    out_dir = Path(out_dir) if out_dir is not None else Path("runs") / f"single-step-{skill}-{time.strftime('%Y%m%d-%H%M%S')}"
    t0 = time.perf_counter()
    if console is None:
        records = run_single_step(skill, specs, objects=objects, poses=poses, attempts=attempts, seed=seed,
                                  workers=workers, backend=backend)
    else:
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        from ..progress import progress

        wins: dict[str, list[int]] = {s.label: [0, 0] for s in specs}
        with progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                      TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                      console=console) as prog:
            bar = prog.add_task(f"{skill}: trials", total=objects * poses * len(specs), info="")

            def on_trial(rec: dict[str, Any], done: int, total: int) -> None:
                w = wins[rec["sampler"]]
                w[0] += int(bool(rec["success"]))
                w[1] += 1
                prog.update(bar, completed=done, info=", ".join(f"{k} {a}/{n}" for k, (a, n) in wins.items()))

            records = run_single_step(skill, specs, objects=objects, poses=poses, attempts=attempts, seed=seed,
                                      workers=workers, backend=backend, on_trial=on_trial)
    rows = summarise(records, specs)
    summary = summary_dict(skill, rows, objects=objects, poses=poses, attempts=attempts, seed=seed, backend=backend,
                           wall_s=time.perf_counter() - t0)
    crashed = [r for r in records if r["error"]]
    summary["crashed_example"] = crashed[0]["error"] if crashed else None
    summary["kind"] = "single-step"
    summary["command"] = command
    write_outputs(skill, records, rows, out_dir, summary, attempts=attempts)
    return summary


def run_pool(fn: Callable[[Any], dict[str, Any]], jobs: Sequence[Any], workers: int,
             take: Callable[[dict[str, Any]], None]) -> None:
    """``take(fn(job))`` for every job: in this process with ``workers <= 1``, else on
    ``workers`` spawned processes, in the order trials finish. An exception (one that
    ``take`` or a job raises, Ctrl-C, SIGTERM) stops the pool at once: the jobs not yet
    started are cancelled and the running workers terminated (:func:`~rpo_framework.pools.stop_pool`).
    The evaluations' results do not depend on it: every trial is seeded from its own job."""
    if workers <= 1:
        for job in jobs:
            take(fn(job))
        return
    import multiprocessing as mp

    ex = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=mp.get_context("spawn"))
    try:
        pending = {ex.submit(fn, job) for job in jobs}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                take(f.result())
    except BaseException:
        stop_pool(ex)
        raise
    ex.shutdown(wait=True)
