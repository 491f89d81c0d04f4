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
``trials.json`` (one record per trial, :data:`~rpo_framework.evaluation.
multistep_records.CSV_FIELDS`), ``summary.json`` (the protocol, the command line, one
row per shape, noise, skeleton and sampler: see :func:`~rpo_framework.evaluation.
multistep_summary.summarise`) and, while the run goes on, ``trials.jsonl`` (each record
as it comes: an interrupted run leaves what it did). ``rpo eval report`` reads these
folders.

This module holds the command and its options; the record and its files are in
:mod:`~rpo_framework.evaluation.multistep_records`, one trial in
:mod:`~rpo_framework.evaluation.multistep_trials`, running them (local or Ray) in
:mod:`~rpo_framework.evaluation.multistep_executors`, the summary in
:mod:`~rpo_framework.evaluation.multistep_summary`.
"""

from __future__ import annotations

import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

from ..errors import RpoError
from ..trial import SUCCESS_CM, SUCCESS_DEG
from .multistep_executors import run_multistep
from .multistep_records import BUDGET_S, CSV_FIELDS, FIRST_SEED, TRIALS, job_key, trial_key, write_trials
from .multistep_summary import summarise
from .multistep_trials import make_jobs
from .problems import SHAPES, SKELETONS, SKIPPED, shape_ranges, skeleton_skills
from .single_step import _jsonable, _split_list, resolve_samplers


#: The depth-noise parameters of ``--noise`` (the task schema's ``perception.noise``).
NOISE_KEYS = ("axial_base", "axial_quadratic", "lateral_px", "quantization")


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
                      extra_csv: str | Path | None = None, resume: bool = False) -> dict[str, Any]:
    """``rpo eval multistep``: check the options, run the trials (with a progress bar on
    ``console`` when given), write the files; returns the summary (``summary.json``).
    ``resume``: ``out_dir`` may hold the trials of an earlier run of the same command (its
    ``trials.jsonl``, also of a run that was stopped); those are kept and only the others
    are run."""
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
    before: list[dict[str, Any]] = []
    wall_before = None
    if resume:
        before = resumable_trials(out, jobs)
        wall_before = _previous_wall(out)
    elif (out / "summary.json").exists() or (out / "trials.jsonl").exists():
        raise RpoError(f"--out {out} already holds multi-step results; give another folder, or --resume to "
                       "finish that run")
    all_jobs = jobs
    done_keys = {trial_key(r) for r in before}
    jobs = [j for j in all_jobs if job_key(j) not in done_keys]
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
    if resume:  # rewritten: a run that was stopped may have left half a line
        with (out / "trials.jsonl").open("w") as f:
            f.writelines(json.dumps(_jsonable({k: r.get(k) for k in CSV_FIELDS})) + "\n" for r in before)
    live = (out / "trials.jsonl").open("a")
    wins: dict[str, list[int]] = {s.label: [0, 0, 0] for s in specs}
    for r in before:
        w = wins[r["sampler"]]
        w[0], w[1], w[2] = w[0] + int(bool(r["success"])), w[1] + int(bool(r["plan_found"])), w[2] + 1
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
            prog.update(bar, completed=len(before) + done, info=", ".join(f"{k} {a}/{b}/{n}" for k, (a, b, n) in wins.items()))

    try:
        if not jobs:
            records_sorted = []
        elif console is None:
            records_sorted = run_multistep(jobs, workers=workers, executor=executor, address=address, on_trial=on_trial)
        else:
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            from ..progress import progress

            if before:
                console.print(f"--resume: {len(before)} of {len(all_jobs)} trials are in {out}/trials.jsonl "
                              f"already; {len(jobs)} to run")
            console.print(f"{len(all_jobs)} trials: {', '.join(shp)} × {', '.join(sks)} × {', '.join(s.label for s in specs)}, "
                          f"seeds {seed}–{seed + trials - 1}, budget {budget_s:g} s"
                          f"{', depth noise' if ns else ''}, {workers} workers ({executor}); results in {out}/")
            for s in skipped:
                console.print(f"[yellow]skipped[/] {s['shape']} {s['skeleton']}: {s['reason']}")
            with progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                          TextColumn("{task.fields[info]} (success/plan/n)"), TimeElapsedColumn(), TimeRemainingColumn(),
                          console=console) as prog:
                bar = prog.add_task("trials", total=len(all_jobs), completed=len(before), info="")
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
        records_sorted = list(records)
    finally:
        live.close()
    rank = {job_key(j): j.index for j in all_jobs}
    records_sorted = sorted([*before, *records_sorted], key=lambda r: rank.get(trial_key(r), 0))
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    if resume:
        summary["resumed_trials"] = len(before)
        summary["wall_s_before"] = wall_before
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


def resumable_trials(out: Path, jobs: Sequence[Any]) -> list[dict[str, Any]]:
    """The trial records in ``out/trials.jsonl`` for ``--resume``: each must be one of
    ``jobs`` (same shape, skeleton, sampler, seed and noise), planned with the same budget,
    backend and sampler settings; a last line cut short by a stopped run is dropped.
    Anything else is an :class:`RpoError` that says what differs."""
    path = out / "trials.jsonl"
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    want = {job_key(j): j for j in jobs}
    kept: dict[tuple, dict[str, Any]] = {}
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            key = trial_key(rec)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            if i == len(lines) - 1:
                break  # the run was stopped while writing it
            raise RpoError(f"--resume: {path} line {i + 1} is not a trial record") from None
        job = want.get(key)
        if job is None:
            raise RpoError(f"--resume: {path} holds a trial this command does not ask for ({key[0]} {key[1]}, "
                           f"sampler {key[2]!r}, seed {key[3]}{', noise' if key[4] else ''}); resume with the command "
                           f"that started the run (summary.json or the first lines of its output)")
        differs = [name for name, a, b in (("budget", float(rec.get("budget_s") or 0), float(job.budget_s)),
                                             ("backend", rec.get("backend"), job.backend),
                                             ("sampler settings", dict(rec.get("settings") or {}),
                                              json.loads(json.dumps(_jsonable(dict(job.spec.settings))))))
                   if a != b]
        if differs:
            raise RpoError(f"--resume: {path} line {i + 1} was planned with another {', '.join(differs)} than this "
                           f"command asks for; resume with the command that started the run")
        kept[key] = rec
    return list(kept.values())


def _previous_wall(out: Path) -> float | None:
    """The wall time an earlier run of ``out`` recorded (its own and any it resumed), if any."""
    try:
        old = json.loads((out / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    own, prev = old.get("wall_s"), old.get("wall_s_before")
    return None if own is None else round(float(own) + float(prev or 0.0), 1)
