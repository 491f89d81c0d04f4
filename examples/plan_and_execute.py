"""Plan and execute a shipped task through rpo's Python API only (no command line).

    python examples/plan_and_execute.py                      # tasks/grasp_pull.yaml, seed 0
    python examples/plan_and_execute.py tasks/pull_grasp.yaml --seed 3 --out runs/pg \\
        --set samplers.default=heuristic

It loads the task (with ``--set``-style overrides), plans it, prints the plan, executes it
in physics in the scene it was planned in, prints each executed step and the final pose
error, and exits 0 when the object reached the goal (1 when not, 2 on a user error such
as a bad task file). The API is described in docs/api.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import rpo

TASKS = Path(__file__).resolve().parents[1] / "tasks"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task", nargs="?", default=str(TASKS / "grasp_pull.yaml"), help="task file")
    ap.add_argument("--seed", type=int, default=0, help="planner seed")
    ap.add_argument("--out", default=None, help="also write plan.json, stats.json and the pictures here")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a task value (dotted.key=value, repeatable)")
    args = ap.parse_args(argv)

    try:
        task = rpo.load_task(args.task, overrides=args.overrides)
        print(f"task {task.name}: {' -> '.join(task.skill_names())} ({task.backend}, samplers {task.samplers.default})")
        with rpo.plan(task, seed=args.seed) as planned:
            stats = planned.plan.stats
            if not planned.found:
                print(f"no plan found ({planned.plan.reason}) after {stats.planning_time_s:.1f} s")
                return 1
            print(f"plan found in {stats.planning_time_s:.1f} s ({stats.samples} samples):")
            for i, step in enumerate(planned.plan.steps, 1):
                # T_o acts on world coordinates; the planned clouds show where the object goes
                moved = step.cloud_after.points.mean(axis=0) - step.cloud_before.points.mean(axis=0)
                R = step.params.T_o[:3, :3]
                turn = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))
                print(f"  {i}. {step.skill}: the object moves {100 * np.linalg.norm(moved):.1f} cm and turns "
                      f"{turn:.0f} deg; palms {', '.join(step.params.T_pc)}")

            def on_step(outcome: rpo.StepOutcome) -> None:
                r = outcome.result
                print(f"  executed {outcome.step + 1}. {outcome.skill}: {'ok' if r.ok else 'missed'} "
                      f"({r.error_cm:.2f} cm / {r.error_deg:.1f} deg from its subgoal)")

            report = rpo.execute(planned, out_dir=args.out, on_step=on_step)
    except rpo.RpoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    print(f"final pose error {report.pose_error_cm:.2f} cm / {report.pose_error_deg:.1f} deg: "
          f"{'SUCCESS' if report.success else 'FAILURE'}")
    if args.out:
        print(f"files in {args.out}/")
    return 0 if report.success else 1


if __name__ == "__main__":
    sys.exit(main())
