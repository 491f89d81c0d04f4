"""The ``rpo`` command line: plugins, validate, schema, plan, run, datagen, train, eval single-step.

``plan``, ``run`` and ``validate`` are thin layers over the Python API
(:mod:`rpo_framework.api`, re-exported as :mod:`rpo`): they parse options, show progress and
print the report. Errors a user can cause are printed as one message (no traceback) with
exit status 2.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from pathlib import Path
from typing import List, Optional, Tuple

import typer
from rich.console import Console
from rich.table import Table

from . import __version__
from .errors import RpoError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="rpo: plan and execute long-horizon manipulation of rigid point-cloud objects.")
out = Console()
err = Console(stderr=True)

SetOpt = typer.Option(None, "--set", help="Override a task value: dotted.key=value (repeatable).")
CloudOpt = typer.Option(None, "--cloud", help="Plan for the object seen in this segmented point cloud (.ply, .pcd or "
                        ".npy; metres, world frame) instead of the simulated one (docs/clouds.md).")
CloudFrameOpt = typer.Option(None, "--cloud-frame", help="Transform from the cloud's frame to the world: 16 numbers "
                             "(4x4, row by row), 7 (x y z qx qy qz qw) or a .npy/.txt file of them.")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"rpo {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """rpo: plan and execute long-horizon manipulation of rigid point-cloud objects."""


@app.command()
def plugins(as_json: bool = typer.Option(False, "--json", help="Print a JSON list of {kind, name, distribution, version, "
                                                            "settings} (settings: the JSON schema of the plugin's "
                                                            "settings, null without one).")) -> None:
    """List every plugin (backends, skills, samplers, preconditions) and any that failed to load."""
    from .registry import get_registry

    reg = get_registry()
    infos = reg.plugins()
    if as_json:
        typer.echo(json.dumps([{**i.as_dict(), "settings": i.settings_schema()} for i in infos], indent=2))
    else:
        table = Table(title="rpo plugins")
        for col in ("kind", "name", "distribution", "version"):
            table.add_column(col)
        for i in infos:
            table.add_row(i.kind, i.name, i.distribution, i.version)
        out.print(table)
    for e in reg.errors:
        err.print(f"[yellow]warning:[/] {e.error}")


@app.command()
def validate(task: Path = typer.Argument(..., help="Task YAML file."), set_: Optional[List[str]] = SetOpt) -> None:
    """Check a task file (schema, references and plugin names); exit 2 listing every problem."""
    from .api import load_task

    t = load_task(task, set_ or [])
    typer.echo(f"{task}: valid task {t.name!r} ({len(t.skeleton)} steps: {' -> '.join(t.skill_names())})")


@app.command()
def schema() -> None:
    """Print the JSON Schema of task files, for an editor's YAML extension (docs/tasks.md)."""
    from .api import task_schema

    typer.echo(json.dumps(task_schema(), indent=2))


@contextlib.contextmanager
def _stdout_to_stderr():
    """Send everything written to file descriptor 1 (C libraries included, e.g. pybullet's
    banner) to stderr, so that ``--json`` output on stdout stays one clean object."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield saved
    finally:
        sys.stdout.flush()
        try:
            import ctypes

            ctypes.CDLL(None).fflush(None)  # C libraries' buffered stdout goes to stderr too
        except (OSError, AttributeError):
            pass
        os.dup2(saved, 1)
        os.close(saved)


def _plan_or_run(task: Path, set_: list[str] | None, seed: int | None, out_dir: Path | None, as_json: bool,
                 execute: bool, gui: bool = False, cloud: tuple[Path | None, str | None] = (None, None)) -> None:
    from .report import print_report

    if as_json:
        with _stdout_to_stderr():
            report, out_dir = _plan_or_run_quiet(task, set_, seed, out_dir, execute, gui, cloud=cloud)
        data = report.as_dict()
        data["out"] = str(out_dir)
        typer.echo(json.dumps(data, indent=2))
    else:
        report, out_dir = _plan_or_run_quiet(task, set_, seed, out_dir, execute, gui, console=out, cloud=cloud)
        print_report(report, out, executed=execute, out_dir=out_dir)
    ok = report.success if execute else bool(report.plan and report.plan.found)
    raise typer.Exit(0 if ok else 1)


def _plan_or_run_quiet(task: Path, set_: list[str] | None, seed: int | None, out_dir: Path | None, execute: bool,
                       gui: bool = False, console: Console = err, cloud: tuple[Path | None, str | None] = (None, None)):
    """``rpo.run`` with a live status line; the files go to ``--out`` or ``runs/<task>-<time>/``."""
    from . import api

    api.check_seed(seed, "--seed")
    api.check_out_dir(out_dir)
    if cloud[0] is None and cloud[1] is not None:
        raise RpoError("--cloud-frame needs --cloud FILE")
    t = api.load_task(task, set_ or [])
    out_dir = out_dir or Path("runs") / f"{t.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    with console.status(f"[bold]{t.name}[/]: building the scene…") as status:
        def progress(info: dict) -> None:
            status.update(f"[bold]{t.name}[/]: planning — pass {info['pass']}, step {info['step'] + 1}/{len(t.skeleton)}, "
                          f"samples {info['samples']}, buffers {info['buffers']}, {info['elapsed_s']:.1f} s")

        def on_step(o) -> None:
            status.update(f"[bold]{t.name}[/]: executed step {o.step + 1} ({o.skill})")

        report = api.run(t, seed, execute=execute, gui=gui, progress=progress, on_step=on_step, cloud=cloud[0],
                         cloud_frame=cloud[1])
    api.write_outputs(report, out_dir)
    return report, out_dir


@app.command()
def plan(task: Path = typer.Argument(..., help="Task YAML file."), seed: Optional[int] = typer.Option(None, help="Planner seed."),
         set_: Optional[List[str]] = SetOpt, out_dir: Optional[Path] = typer.Option(None, "--out", help="Output folder."),
         as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
         cloud: Optional[Path] = CloudOpt, cloud_frame: Optional[str] = CloudFrameOpt) -> None:
    """Build the scene, observe and plan; do not execute."""
    _plan_or_run(task, set_, seed, out_dir, as_json, execute=False, cloud=(cloud, cloud_frame))


@app.command()
def run(task: Path = typer.Argument(..., help="Task YAML file."), seed: Optional[int] = typer.Option(None, help="Planner seed."),
        set_: Optional[List[str]] = SetOpt, out_dir: Optional[Path] = typer.Option(None, "--out", help="Output folder (default runs/<task>-<time>/)."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
        gui: bool = typer.Option(False, "--gui", help="Watch it in the backend's viewer: execution in real time, each "
                                 "step's planned clouds and palm contacts drawn (needs a display; exit 2 at once without)."),
        cloud: Optional[Path] = CloudOpt, cloud_frame: Optional[str] = CloudFrameOpt,
        no_video: bool = typer.Option(False, "--no-video", help="Do not film the execution (same as --set execution.video=false).")) -> None:
    """Build the scene, observe, plan and execute in physics; report the result (exit 0 on success)."""
    _plan_or_run(task, [*(set_ or []), "execution.video=false"] if no_video else set_, seed, out_dir, as_json,
                 execute=True, gui=gui, cloud=(cloud, cloud_frame))


@app.command()
def replay(run_dir: Path = typer.Argument(..., help="A run's folder (runs/<task>-<time>/) written by rpo run."),
           as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout.")) -> None:
    """Execute a run's recorded joint trajectories again in a fresh scene (no planning); report where the
    object ends and its error to the run's final pose (exit 0 within 1 cm / 5 deg, else 1)."""
    from .replay import replay_run

    if as_json:
        with _stdout_to_stderr():
            res = replay_run(run_dir)
        typer.echo(json.dumps(res.as_dict(), indent=2))
    else:
        from .replay import print_replay

        with out.status(f"replaying {run_dir}…") as status:
            res = replay_run(run_dir, on_step=lambda i, skill: status.update(f"replayed step {i + 1} ({skill})"))
        print_replay(res, out)
    raise typer.Exit(0 if res.matches else 1)


@app.command()
def datagen(skill: Optional[str] = typer.Option(None, help="Skill to generate data for (e.g. pull_right)."),
            samples: int = typer.Option(1000, help="Kept samples to generate."),
            out_dir: Optional[Path] = typer.Option(None, "--out", help="Dataset folder (with --export-view: the view file)."),
            workers: int = typer.Option(0, help="Local worker processes (default: all cores)."),
            executor: str = typer.Option("local", help="local | ray"),
            address: Optional[str] = typer.Option(None, help="Ray cluster address (default: a local Ray instance)."),
            seed: int = typer.Option(0, help="Base seed; shard i draws its attempts from (seed, i)."),
            shard_size: int = typer.Option(50, help="Kept samples per shard file."),
            resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run in --out."),
            backend: str = typer.Option("pybullet", help="Backend plugin to simulate with."),
            size_range: Tuple[float, float] = typer.Option((0.05, 0.10), "--size-range",
                                                           help="Cuboid side lengths MIN MAX in metres (recorded in the manifest)."),
            oracle_set: Optional[List[str]] = typer.Option(None, "--oracle-set",
                                                           help="Oracle sampler setting KEY=VALUE (YAML value; recorded in the manifest); repeatable."),
            compact: bool = typer.Option(False, "--compact",
                                         help="Store only what training reads (about 4.5 kB a sample instead of 143 kB; "
                                              "small enough to commit)."),
            inspect: Optional[Path] = typer.Option(None, "--inspect", help="Print what a dataset folder holds and exit."),
            export_view: Optional[Path] = typer.Option(None, "--export-view",
                                                       help="Write the training view of this dataset folder to --out (a *.view.npz file) and exit.")) -> None:
    """Generate self-supervised training data from real skill executions (oracle sampler)."""
    import os

    if export_view is not None:
        from .datagen.view import export_view as write_view

        if out_dir is None:
            raise RpoError("rpo datagen --export-view DIR needs --out FILE.view.npz")
        info = write_view(export_view, out_dir)
        out.print(f"wrote {info['path']}: {info['samples']} samples, {info['bytes'] / 2**20:.1f} MiB "
                  f"(manifest sha256 {info['manifest_sha256'][:12]})")
        return

    if inspect is not None:
        from .datagen.inspect import summarize

        info = summarize(inspect)
        table = Table(title=f"dataset {inspect}")
        table.add_column("what")
        table.add_column("value")
        for k, v in info.items():
            table.add_row(k, json.dumps(v) if isinstance(v, (dict, list)) else (f"{v:.3f}" if isinstance(v, float) else str(v)))
        out.print(table)
        return
    if skill is None or out_dir is None:
        raise RpoError("rpo datagen needs --skill and --out (or --inspect DIR)")
    if executor not in ("local", "ray"):
        raise RpoError(f"--executor must be local or ray, not {executor!r}")
    if samples < 1 or shard_size < 1:
        raise RpoError("--samples and --shard-size must be positive")
    if resume:
        _check_resumable(out_dir)
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

    from .datagen.generate import check_size_range, generate
    from .progress import progress

    size_range = check_size_range(size_range)
    from .yaml_input import apply_overrides

    oracle_settings = apply_overrides({}, oracle_set or [])  # KEY=VALUE, YAML values
    workers = workers or os.cpu_count() or 1
    with progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
                  TimeElapsedColumn(), console=out) as prog:
        bar = prog.add_task(f"{skill}: kept", total=samples, info="")

        def on_progress(c: dict) -> None:
            rate = c.get("new_kept", c["kept"]) / max(c["attempts"], 1)
            eta = f"ETA {c['eta_s'] / 60:.0f} min" if c.get("eta_s") else "ETA -"
            prog.update(bar, completed=min(c["kept"], samples),
                        info=f"attempts {c['attempts']}, success {100 * rate:.0f}%, {c['per_min']:.1f}/min, {eta}")

        man = generate(skill, samples, out_dir, workers=workers, executor=executor, address=address, seed=seed,
                       shard_size=shard_size, resume=resume, backend=backend, size_range=tuple(size_range),
                       oracle_settings=oracle_settings, on_progress=on_progress, compact=compact)
    out.print(f"{man['samples']} samples of {skill} from {man['objects']} objects in {len(man['shards'])} shards "
              f"({man['attempts']} attempts) in {out_dir}/")


def _check_resumable(out_dir: Path) -> None:
    """``--resume`` of ``rpo datagen``: the folder, when it holds a manifest, must hold one
    this version can continue (one RpoError naming the file otherwise)."""
    from .datagen.format import read_manifest

    if out_dir.exists() and not out_dir.is_dir():
        raise RpoError(f"--resume: {out_dir} is a file, not a dataset folder")
    if not (out_dir / "manifest.json").exists():
        return
    man = read_manifest(out_dir)
    missing = [k for k in ("seed", "shard_size") if k not in man]
    missing += [f"shards.{i}.shard" for i, e in enumerate(man["shards"]) if "shard" not in e]
    if missing:
        raise RpoError(f"--resume: {out_dir / 'manifest.json'} was not written by rpo datagen (no {', '.join(missing[:3])})")


@app.command()
def train(skill: str = typer.Option(..., help="Skill whose sampler to train (e.g. pull_right)."),
          model: str = typer.Option("joint_mask", help="joint_mask | indep_mask | joint_trans | pointnet"),
          data: List[Path] = typer.Option(..., help="Dataset folder made by rpo datagen, or its training view (*.view.npz); repeat to train on several."),
          out_dir: Optional[Path] = typer.Option(None, "--out", help="Run folder (default models/<model>/<skill>/, where the samplers look)."),
          epochs: int = typer.Option(100, help="Maximum epochs (early stopping on validation loss)."),
          batch_size: int = typer.Option(64, help="Batch size."),
          lr: float = typer.Option(1e-3, help="Adam learning rate."),
          patience: int = typer.Option(10, help="Epochs without validation improvement before stopping."),
          val_fraction: float = typer.Option(0.1, help="Fraction of objects held out for validation."),
          seed: int = typer.Option(0, help="Seed of the split, initialisation and batches."),
          resume: bool = typer.Option(False, "--resume", help="Continue from the last checkpoint in --out."),
          loss: Optional[List[str]] = typer.Option(None, "--loss", help="Loss weight KEY=VALUE (position, orientation, mask, kl, subgoal, contact); repeatable."),
          init_from: Optional[Path] = typer.Option(None, "--init-from", help="Start from this checkpoint's weights (run folder or model card of the same variant, arms and size), e.g. fine-tune pick_place from grasp_reorient.")) -> None:
    """Train a learned sampler (GAT-CVAE or PointNet++-CVAE) on data from rpo datagen."""
    from .datagen.format import read_manifest
    from .learning.cli import train_command

    for folder in data:  # a broken manifest is one message (the folder's other checks follow in train_command)
        if (folder / "manifest.json").is_file():
            read_manifest(folder)
    if init_from is not None:
        from .learning.checkpoint import read_card

        read_card(init_from)  # a missing or truncated card fails before the data are loaded
    res = train_command(skill=skill, model=model, data=data if len(data) > 1 else data[0], out=out_dir, epochs=epochs, batch_size=batch_size,
                        resume=resume, seed=seed, lr=lr, val_fraction=val_fraction, patience=patience,
                        loss_weights=loss, init_from=init_from)
    out.print(f"trained {model} for {skill}: {res.epochs_run} epochs, best validation loss {res.best_loss:.4f} "
              f"(epoch {res.best_epoch}){' — stopped early' if res.stopped_early else ''}; checkpoints in {res.out_dir}/")


eval_app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                       help="Benchmarks of the paper's evaluation protocols.")
app.add_typer(eval_app, name="eval")


def _warn_crashed(rows: list[dict], summary: dict) -> None:
    """One warning line when an evaluation's trials raised errors (they count as failures)."""
    crashed = sum(r["crashed"] for r in rows)
    if crashed:
        err.print(f"[yellow]warning:[/] {crashed} trials raised errors (counted as failures), e.g. {summary['crashed_example']}")


def _eval_summary(run, to_json, as_json: bool, /, *args, **kwargs):
    """Run an ``rpo eval`` command. With ``--json`` its progress goes to stderr, its summary is
    printed as one JSON object on stdout, and None is returned; else the summary is returned."""
    if not as_json:
        return run(*args, console=out, **kwargs)
    with _stdout_to_stderr():
        summary = run(*args, console=err, **kwargs)
    typer.echo(to_json(summary))
    return None


@eval_app.command("single-step")
def eval_single_step(
        skill: str = typer.Option(..., help="Skill to evaluate (e.g. pull_right, push_right, grasp_reorient)."),
        sampler: Optional[List[str]] = typer.Option(None, "--sampler", help="Sampler plugin(s): NAME[,NAME...] (repeatable)."),
        ablation: Optional[List[str]] = typer.Option(None, "--ablation", help="Ablation file(s) (tasks/ablations/*.yaml): FILE[,FILE...] (repeatable)."),
        set_: Optional[List[str]] = typer.Option(None, "--set", help="Override a sampler setting: key=value for every sampler, or SAMPLER.key=value (SAMPLER: a plugin name or an ablation file's stem); repeatable."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object on stdout."),
        workers: int = typer.Option(2, help="Worker processes (results do not depend on it)."),
        objects: int = typer.Option(19, help="Novel cuboids."),
        poses: int = typer.Option(6, help="Random stable start poses per cuboid."),
        attempts: int = typer.Option(15, help="Proposals per trial; success needs a feasible one among them."),
        out_dir: Optional[Path] = typer.Option(None, "--out", help="Output folder (default runs/single-step-<skill>-<time>/)."),
        seed: int = typer.Option(0, help="Benchmark seed: the cuboids, start poses and sampler draws."),
        backend: str = typer.Option("pybullet", help="Backend plugin to simulate with.")) -> None:
    """The paper's single-step protocol: success rate, errors, contact kept, feasible within 15; CSV and bar charts."""
    from .evaluation.single_step import single_step_command, summary_table, to_json

    from .evaluation.multistep import command_line

    kwargs = dict(objects=objects, poses=poses, attempts=attempts, seed=seed, workers=workers, backend=backend,
                  out_dir=out_dir, command=command_line())
    summary = _eval_summary(single_step_command, to_json, as_json, skill, sampler, ablation, set_ or [], **kwargs)
    if summary is None:
        return
    out.print(summary_table(skill, summary["samplers"], objects * poses, attempts))
    _warn_crashed(summary["samplers"], summary)
    files = summary["files"]
    out.print(f"per-trial results: {files['csv']}; charts: {files['success_png']}, {files['breakdown_png']}; "
              f"wall time {summary['wall_s']:.0f} s")


@eval_app.command("multistep")
def eval_multistep(
        skeletons: Optional[List[str]] = typer.Option(None, "--skeletons", help="Plan skeletons: PG, GP, PGP (comma-separated or repeated; default all three)."),
        sampler: Optional[List[str]] = typer.Option(None, "--sampler", help="Sampler plugin(s), planned on the same problems: NAME[,NAME...] (repeatable)."),
        ablation: Optional[List[str]] = typer.Option(None, "--ablation", help="Sampler rows from ablation files (tasks/ablations/*.yaml): FILE[,FILE...] (repeatable)."),
        set_: Optional[List[str]] = typer.Option(None, "--set", help="Override a sampler setting: key=value for every sampler, or SAMPLER.key=value; repeatable."),
        trials: int = typer.Option(30, help="Problems per skeleton and shape (seeds --seed, --seed + 1, ...)."),
        seed: int = typer.Option(1000, help="First problem seed."),
        budget_s: float = typer.Option(60.0, "--budget-s", help="Planning budget per problem (s, wall clock)."),
        workers: int = typer.Option(2, help="Worker processes (with --executor ray and no --address: CPUs of the local Ray instance); results do not depend on it."),
        backend: str = typer.Option("pybullet", help="Backend plugin to simulate with."),
        noise: bool = typer.Option(False, "--noise", help="Depth noise on the cameras (the task schema's perception.noise model, its default parameters)."),
        noise_set: Optional[List[str]] = typer.Option(None, "--noise-set", help="A noise parameter KEY=VALUE (axial_base, axial_quadratic, lateral_px, quantization); implies --noise; repeatable."),
        shapes: Optional[List[str]] = typer.Option(None, "--shapes", help="Object shapes: cuboid, cylinder, bottle (comma-separated or repeated; default cuboid)."),
        range_: Optional[List[str]] = typer.Option(None, "--range", help="A shape's parameter range SHAPE.PARAM=LOW:HIGH, e.g. cuboid.side=0.05:0.09, cylinder.radius=0.025:0.04, bottle.height=0.1:0.16; repeatable."),
        executor: str = typer.Option("local", help="local | ray"),
        address: Optional[str] = typer.Option(None, help="Ray cluster address (default: a local Ray instance)."),
        out_dir: Optional[Path] = typer.Option(None, "--out", help="Output folder (default runs/multistep-<time>/)."),
        resume: bool = typer.Option(False, "--resume", help="Keep the trials already in --out (an earlier run of the same command, also one that was stopped) and run only the others."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object on stdout.")) -> None:
    """The paper's multi-step protocol (Table 1): success, plan found, planning time, samples, failures; CSV and JSON."""
    from .evaluation.multistep import command_line, multistep_command, to_json
    from .evaluation.multistep_summary import summary_tables

    kwargs = dict(skeletons=skeletons, samplers=sampler, ablations=ablation, overrides=set_ or [], trials=trials,
                  seed=seed, budget_s=budget_s, workers=workers, backend=backend, noise=noise, noise_set=noise_set or [],
                  shapes=shapes, ranges=range_ or [], executor=executor, address=address, out_dir=out_dir,
                  command=command_line(), resume=resume)
    summary = _eval_summary(multistep_command, to_json, as_json, **kwargs)
    if summary is None:
        return
    for table in summary_tables(summary["rows"], budget_s):
        out.print(table)
    _warn_crashed(summary["rows"], summary)
    files = summary["files"]
    out.print(f"per-trial results: {files['csv']}, {files['trials_json']}; summary: {files['summary_json']}; "
              f"wall time {summary['wall_s']:.0f} s")


@eval_app.command("report")
def eval_report(
        results: List[Path] = typer.Argument(..., metavar="RESULTS...", help="Result folders or files of rpo eval multistep (summary.json, trials.json, trials.csv, trials.jsonl) and rpo eval single-step (its folder or summary.json); several multi-step results are merged."),
        out_dir: Optional[Path] = typer.Option(None, "--out", help="Folder of REPORT.md and its plots (default runs/report-<time>/)."),
        title: str = typer.Option("rpo: the paper's experiments, re-measured", help="The report's title.")) -> None:
    """A Markdown report with plots: Table 1, Fig. 4, noise, shapes, failure modes, the paper's claims."""
    from .evaluation.report import report_command

    info = report_command(results, out_dir=out_dir, title=title)
    for w in info["warnings"]:
        err.print(f"[yellow]warning:[/] {w}")
    out.print(f"report: {info['report']} ({len(info['plots'])} plots); {info['trials']} multi-step trials, "
              f"{info['single_step_rows']} single-step rows; claims: "
              + ", ".join(f"{c['claim']}: {c['verdict']}" for c in info["claims"]))


def main(argv: list[str] | None = None) -> int:
    import signal

    def _terminate(signum, frame):  # SIGTERM ends a run like Ctrl-C: workers stopped, files consistent
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread
        pass
    try:
        # without standalone mode click returns a command's exit code (a typer.Exit it
        # caught) instead of raising it
        rc = app(args=argv, standalone_mode=False)
    except RpoError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return RpoError.exit_code
    except typer.Exit as exc:
        return exc.exit_code
    except SystemExit as exc:  # click's own usage errors
        return int(exc.code or 0)
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    except Exception as exc:
        import click

        if isinstance(exc, click.exceptions.ClickException):
            exc.show()
            return exc.exit_code
        if isinstance(exc, click.exceptions.Abort):
            return 1
        raise
    return rc if isinstance(rc, int) else 0


if __name__ == "__main__":
    sys.exit(main())
