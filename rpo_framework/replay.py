"""``rpo replay RUN_DIR``: execute a run's recorded joint trajectories again, without planning.

A run's folder holds the task as it ran (``task.yaml``, overrides applied) and, in
``plan.json``'s ``execution`` block, every call its skills made to the simulator, in order:
``execute`` (a joint trajectory) and ``step`` (holding still) — see docs/run-outputs.md.
:func:`replay_run` builds the task's scene afresh on the same backend, resets it with the
run's seed, makes the same calls and compares where the object ends with the pose the run
recorded at its end (``execution.final_pose``). Nothing is planned, sampled or observed;
the object moves only by the palms' contact, as in the run.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import RpoError
from .geometry import from_pose7, pose_error, to_pose7
from .interfaces import JointTrajectory

#: A replay "ends where the run did" within these (the test's and the CLI's tolerance).
MATCH_CM, MATCH_DEG = 1.0, 5.0


@dataclass
class ReplayResult:
    task: str
    backend: str
    steps: int
    calls: int
    final_pose: np.ndarray
    recorded_final_pose: np.ndarray
    error_cm: float
    error_deg: float
    wall_s: float
    #: per replayed step: where the object was after it, in the run and in the replay
    step_errors: list[dict[str, Any]] = field(default_factory=list)

    @property
    def matches(self) -> bool:
        return self.error_cm <= MATCH_CM and self.error_deg <= MATCH_DEG

    def as_dict(self) -> dict[str, Any]:
        return {"task": self.task, "backend": self.backend, "steps": self.steps, "calls": self.calls,
                "final_pose": [round(float(x), 6) for x in to_pose7(self.final_pose)],
                "recorded_final_pose": [round(float(x), 6) for x in to_pose7(self.recorded_final_pose)],
                "error_cm": round(self.error_cm, 4), "error_deg": round(self.error_deg, 3),
                "matches": self.matches, "tolerance": {"cm": MATCH_CM, "deg": MATCH_DEG},
                "per_step": self.step_errors, "wall_s": round(self.wall_s, 2)}


@dataclass
class RunRecord:
    """What a run's folder says about its execution (validated)."""

    folder: Path
    task: Any  # rpo_framework.task.Task
    seed: int
    backend: str
    final_pose: np.ndarray
    steps: list[dict[str, Any]]


def _pose7(value: Any, where: str) -> np.ndarray:
    try:
        v = np.asarray(value, float)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (7,) or not np.all(np.isfinite(v)) or np.linalg.norm(v[3:]) < 1e-6:
        raise RpoError(f"{where}: expected a pose (x, y, z, qx, qy, qz, qw)")
    return from_pose7(v)


def _calls(step: dict, i: int, src: str) -> list[tuple]:
    """The calls of executed step ``i``, checked: ``("execute", q, dt, label)`` or
    ``("step", seconds)``."""
    out = []
    calls = step.get("calls") if isinstance(step, dict) else None
    if not isinstance(calls, list):
        raise RpoError(f"{src}: execution.steps.{i}.calls: expected a list of simulator calls")
    for k, c in enumerate(calls):
        where = f"{src}: execution.steps.{i}.calls.{k}"
        kind = c.get("call") if isinstance(c, dict) else None
        if kind == "execute":
            try:
                q = np.asarray(c["q"], float)
                dt = float(c["dt"])
            except (KeyError, TypeError, ValueError):
                raise RpoError(f"{where}: an execute call needs q (rows of 14 joint values) and dt") from None
            if q.ndim != 2 or q.shape[1] != 14 or len(q) == 0 or not np.all(np.isfinite(q)):
                raise RpoError(f"{where}.q: expected rows of 14 finite joint values, got shape {q.shape}")
            if not (np.isfinite(dt) and dt > 0):
                raise RpoError(f"{where}.dt: expected a positive number of seconds")
            out.append(("execute", q, dt, str(c.get("label", ""))))
        elif kind == "step":
            try:
                seconds = float(c["seconds"])
            except (KeyError, TypeError, ValueError):
                raise RpoError(f"{where}: a step call needs seconds") from None
            if not (np.isfinite(seconds) and 0 <= seconds <= 3600):
                raise RpoError(f"{where}.seconds: expected seconds in [0, 3600]")
            out.append(("step", seconds))
        else:
            raise RpoError(f"{where}: unknown call {kind!r} (expected execute or step)")
    return out


def load_run(folder: str | Path, registry: Any = None) -> RunRecord:
    """Read and check a run's folder; one :class:`RpoError` naming the problem otherwise."""
    from .task import load_task
    from .yaml_input import read_text_file

    folder = Path(folder)
    if not folder.exists():
        raise RpoError(f"run folder not found: {folder}")
    if not folder.is_dir():
        raise RpoError(f"{folder} is not a run folder (a file, not a folder)")
    plan_file, task_file = folder / "plan.json", folder / "task.yaml"
    if not plan_file.exists():
        raise RpoError(f"{folder} is not a run folder of rpo run (no plan.json)")
    text = read_text_file(plan_file, what="plan file", max_bytes=1 << 30)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RpoError(f"{plan_file}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(data, dict):
        raise RpoError(f"{plan_file}: expected a JSON object")
    ex = data.get("execution")
    if ex is None:
        why = "the plan was not executed (rpo plan, or no plan found)" if "found" in data else "no execution block"
        raise RpoError(f"{plan_file}: nothing to replay: {why}")
    if not isinstance(ex, dict) or not isinstance(ex.get("steps"), list):
        raise RpoError(f"{plan_file}: execution: expected an object with a list of steps")
    steps = []
    for i, s in enumerate(ex["steps"]):
        calls = _calls(s, i, str(plan_file))
        after = s.get("object_pose_after")
        steps.append({"skill": str(s.get("skill", "")), "calls": calls,
                      "after": None if after is None else _pose7(after, f"{plan_file}: execution.steps.{i}.object_pose_after")})
    if not any(s["calls"] for s in steps):
        raise RpoError(f"{plan_file}: nothing to replay: the execution made no simulator calls")
    final = _pose7(ex.get("final_pose"), f"{plan_file}: execution.final_pose")
    if not task_file.exists():
        raise RpoError(f"{folder}: no task.yaml (the task the run ran), cannot rebuild its scene")
    task = load_task(task_file, registry=registry)
    seed = data.get("seed", task.planner.seed)
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**63:
        raise RpoError(f"{plan_file}: seed: expected a non-negative integer")
    backend = ex.get("backend") or task.backend
    if backend != task.backend:
        raise RpoError(f"{plan_file}: the run executed on {backend!r} but task.yaml names {task.backend!r}")
    return RunRecord(folder=folder, task=task, seed=seed, backend=backend, final_pose=final, steps=steps)


def replay_run(folder: str | Path, registry: Any = None,
               on_step: Any = None) -> ReplayResult:
    """Replay a run's recorded execution in a fresh scene (see the module notes)."""
    from .registry import get_registry

    registry = registry or get_registry()
    rec = load_run(folder, registry)
    t0 = time.perf_counter()
    backend = registry.create("backend", rec.backend, **rec.task.backend_settings)
    n_calls = 0
    step_errors = []
    try:
        backend.build_scene(rec.task)
        backend.reset(rec.seed)
        for i, st in enumerate(rec.steps):
            for c in st["calls"]:
                if c[0] == "execute":
                    backend.execute(JointTrajectory(q=c[1], dt=c[2], label=c[3]))
                else:
                    backend.step(c[1])
                n_calls += 1
            entry: dict[str, Any] = {"step": i, "skill": st["skill"]}
            if st["after"] is not None:
                cm, deg = pose_error(backend.object_pose(), st["after"])
                entry.update(error_cm=round(float(cm), 4), error_deg=round(float(deg), 3))
            step_errors.append(entry)
            if on_step is not None:
                on_step(i, st["skill"])
        final = np.asarray(backend.object_pose(), float)
    finally:
        backend.close()
    cm, deg = pose_error(final, rec.final_pose)
    return ReplayResult(task=rec.task.name, backend=rec.backend, steps=len(rec.steps), calls=n_calls, final_pose=final,
                        recorded_final_pose=rec.final_pose, error_cm=float(cm), error_deg=float(deg),
                        wall_s=time.perf_counter() - t0, step_errors=step_errors)


def print_replay(res: ReplayResult, console: Any) -> None:
    """The terminal summary of a replay (``console``: a rich Console)."""
    d = res.as_dict()
    console.print(f"replayed {res.task} on {res.backend}: {res.steps} steps, {res.calls} simulator calls "
                  f"in {res.wall_s:.1f} s")
    for e in res.step_errors:
        if "error_cm" in e:
            console.print(f"  after step {e['step'] + 1} {e['skill']}: {e['error_cm']:.3f} cm / "
                          f"{e['error_deg']:.2f}° from the run")
    console.print(f"final object pose  {d['final_pose'][:3]} quat {d['final_pose'][3:]}")
    console.print(f"the run ended at   {d['recorded_final_pose'][:3]} quat {d['recorded_final_pose'][3:]}")
    console.print(f"error to the run's final pose: {res.error_cm:.3f} cm / {res.error_deg:.2f}° — "
                  + ("[bold green]matches[/]" if res.matches else "[bold red]differs[/]"))
