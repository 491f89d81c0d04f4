"""Reporting a run: the terminal summary, ``plan.json``, ``stats.json``, ``task.yaml``,
pictures, the 3D plan ``plan.glb`` and the video ``execution.mp4`` (``.gif``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from .geometry import matrix_to_rpy, to_pose7
from .session import RunReport, step_dict


def _fmt_T(T: np.ndarray) -> str:
    p = T[:3, 3]
    r = np.degrees(matrix_to_rpy(T[:3, :3]))
    return f"xyz ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) rpy ({r[0]:+.0f}, {r[1]:+.0f}, {r[2]:+.0f})°"


def print_report(report: RunReport, console: Console, executed: bool, out_dir: Path | None = None) -> None:
    plan = report.plan
    if plan is None:
        console.print("[red]no plan was attempted[/]")
        return
    st = plan.stats
    if plan.found:
        table = Table(title=f"plan for {report.task} (seed {report.seed})")
        for col in ("step", "skill", "subgoal T_o", "contacts T_pc"):
            table.add_column(col)
        for i, s in enumerate(plan.steps):
            contacts = "\n".join(f"{arm}: {_fmt_T(T)}" for arm, T in s.params.T_pc.items())
            table.add_row(str(i + 1), s.skill, _fmt_T(s.params.T_o), contacts)
        console.print(table)
    else:
        console.print(f"[red]no plan found[/] ({plan.reason})")
    fails = ", ".join(f"{k} {v}" for k, v in st.as_dict()["failures"].items() if v) or "none"
    console.print(f"planning time {st.planning_time_s:.2f} s (sampling {st.sampling_time_s:.2f} s, checking "
                  f"{st.checking_time_s:.2f} s), samples {st.samples} {st.samples_per_step}, passes {st.passes}")
    console.print(f"feasibility checks: stage 1 {st.checks_stage1}, stage 2 {st.checks_stage2}; failures: {fails}")
    if executed and plan.found:
        for o in report.executed:
            r = o.result
            console.print(f"  executed step {o.step + 1} {o.skill}: {'ok' if r.ok else 'FAILED'} — error to subgoal "
                          f"{r.error_cm:.2f} cm / {r.error_deg:.1f}°, contact kept {r.contact_kept} {r.reason}")
        for r in report.replans:
            if r.get("lost"):
                console.print(f"  stopped before step {r['before_step'] + 1}: the cameras see {r['seen_points']} points "
                              "of the object (it is off its surface or out of view), nothing to plan from")
                continue
            what = (f"step {r['before_step'] + 1} missed, tried again: the object was" if r.get("retry") else
                    f"replanned before step {r['before_step'] + 1}: the object was")
            console.print(f"  {what} {r['offset_cm']:.1f} cm / "
                          f"{r['offset_deg']:.1f}° off the plan; {'new plan' if r['found'] else 'no plan'} in "
                          f"{r['planning_time_s']:.1f} s ({r['samples']} samples)")
        if report.pose_error_cm is not None:
            console.print(f"final pose error to the goal: {report.pose_error_cm:.2f} cm / {report.pose_error_deg:.1f}°")
        console.print("[bold green]SUCCESS[/]" if report.success else "[bold red]FAILURE[/]")
    rec = report.recording
    if executed and rec is not None and rec.video is not None:
        console.print(video_summary(rec.video, report.wall_s))
    if out_dir is not None:
        console.print(f"outputs in {out_dir}/")


def write_outputs(report: RunReport, out_dir: Path) -> None:
    """plan.json (with the executed joint trajectories), stats.json, task.yaml, PNGs (scene
    before, after each step, planned clouds), plan.glb and the execution's video."""
    out_dir.mkdir(parents=True, exist_ok=True)
    plan = report.plan
    plan_data: dict[str, Any] = {
        "task": report.task, "seed": report.seed, "found": bool(plan and plan.found),
        "start_pose": to_pose7(report.start_pose).tolist() if report.start_pose is not None else None,
        "goal_pose": to_pose7(report.goal_pose).tolist() if report.goal_pose is not None else None,
        "steps": [step_dict(s) for s in (plan.steps if plan else [])],
    }
    if report.cloud is not None:  # planned for a user's cloud (rpo_framework.cloud)
        plan_data["cloud"] = report.cloud
    rec = report.recording
    if rec is not None and rec.video is not None:
        _move_video(rec.video, out_dir)
    text = json.dumps(plan_data, indent=2)
    if rec is not None:  # the executed joint trajectories (docs/run-outputs.md)
        text = text[:text.rindex("}")].rstrip() + ',\n  "execution": ' + _execution_json(rec.as_dict()) + "\n}"
    (out_dir / "plan.json").write_text(text + "\n")
    (out_dir / "stats.json").write_text(json.dumps(report.as_dict(), indent=2))
    if report.task_spec is not None:
        import yaml

        (out_dir / "task.yaml").write_text(
            f"# the task of this run, as validated (overrides applied); rpo replay {out_dir} reads it\n"
            + yaml.safe_dump(report.task_spec.model_dump(mode="json"), sort_keys=False))
    if report.task_spec is not None:
        from .plan3d import write_plan_glb

        write_plan_glb(out_dir / "plan.glb", report.task_spec.surfaces,
                       report.observation.object_points if report.observation is not None else None,
                       list(plan.steps) if plan and plan.found else [])
    _save_png(report.images.get("before"), out_dir / "scene_0_before.png")
    for o in report.executed:
        _save_png(o.image, out_dir / f"scene_{o.step + 1}_after_{o.skill}.png")
    if plan and plan.found:
        surf = report.observation.surface_points if report.observation else {}
        for i, s in enumerate(plan.steps):
            save_plan_picture(s, surf, out_dir / f"plan_{i + 1}_{s.skill}.png", title=f"step {i + 1}: {s.skill}")


def _execution_json(ex: dict[str, Any]) -> str:
    """The ``execution`` block of plan.json as JSON text with one simulator call a line
    (their joint arrays would otherwise take a line per number)."""
    def one(v: Any) -> str:
        return json.dumps(v, separators=(", ", ": "))

    steps = []
    for st in ex["steps"]:
        head = ",\n".join(f"      {one(k)}: {one(v)}" for k, v in st.items() if k != "calls")
        calls = ",\n".join(f"        {json.dumps(c, separators=(',', ':'))}" for c in st["calls"])
        steps.append(f"    {{\n{head},\n      \"calls\": [\n{calls}\n      ]\n    }}")
    fields = ",\n".join(f"    {one(k)}: {one(v)}" for k, v in ex.items() if k != "steps")
    return "{\n" + fields + ',\n    "steps": [\n' + ",\n".join(steps) + "\n    ]\n  }"


def _move_video(info: Any, out_dir: Path) -> None:
    """Move the recorded video from its temporary folder into ``out_dir`` as
    ``execution.mp4`` / ``.gif`` (copy it when it is already in another run's folder)."""
    src = Path(info.path) if info.path is not None else None
    if src is None or not src.is_file():
        return
    target = out_dir / f"execution{src.suffix}"
    if src.resolve() != target.resolve():
        if info.cleanup is not None and info.cleanup.alive:
            shutil.move(str(src), target)
            info.cleanup()  # the temporary folder
        else:
            shutil.copy2(src, target)
    info.path = target


def video_summary(info: Any, run_wall_s: float | None = None) -> str:
    """One line about the video for the terminal."""
    if info is None:
        return ""
    if info.path is None:
        return info.reason or "no video"
    share = f", {100 * info.total_s / run_wall_s:.0f} % of the run's {run_wall_s:.0f} s" if run_wall_s else ""
    return (f"video: {info.path.name} ({info.frames} frames, {info.width}x{info.height} at {info.fps:g} fps, "
            f"x{info.speed:g}; filming took {info.total_s:.1f} s{share})")


def _save_png(img: np.ndarray | None, path: Path) -> None:
    if img is None:
        return
    from PIL import Image

    Image.fromarray(np.asarray(img, np.uint8)).save(path)


def save_plan_picture(step: Any, surfaces: dict[str, np.ndarray], path: Path, title: str = "") -> None:
    """Top and side views of a planned step: surfaces (grey), cloud before (red), after
    (blue), palm contacts (green: position and pad normal)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    views = [("top (x, y)", 0, 1), ("side (x, z)", 0, 2)]
    before, after = step.cloud_before.points, step.cloud_after.points
    for ax, (name, a, b) in zip(axes, views):
        for pts in surfaces.values():
            sub = pts[:: max(1, len(pts) // 3000)]
            ax.scatter(sub[:, a], sub[:, b], s=0.5, c="0.8")
        ax.scatter(before[:, a], before[:, b], s=1, c="tab:red", label="cloud before")
        ax.scatter(after[:, a], after[:, b], s=1, c="tab:blue", label="cloud after (planned)")
        for arm, T in step.params.T_pc.items():
            p, n = T[:3, 3], -T[:3, 1]
            ax.scatter([p[a]], [p[b]], c="tab:green", s=40, marker="o")
            ax.annotate("", xy=(p[a] + 0.05 * n[a], p[b] + 0.05 * n[b]), xytext=(p[a], p[b]),
                        arrowprops=dict(arrowstyle="->", color="tab:green"))
            ax.text(p[a], p[b], f" {arm}", color="tab:green", fontsize=8)
        ax.set_title(name)
        ax.set_aspect("equal")
        pts = np.vstack([before, after])
        c = pts.mean(0)
        ax.set_xlim(c[a] - 0.35, c[a] + 0.35)
        ax.set_ylim(c[b] - 0.3, c[b] + 0.3)
    axes[0].legend(loc="upper right", fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
