#!/usr/bin/env python
"""How a grasp holds: each palm's normal force and the object's turn in the palms, phase by
phase, with and without depth noise.

For the single-step problems of ``rpo eval single-step`` (its cuboids and start poses,
``--seed``), a sampler proposes 15 parameter sets and the first feasible one is executed,
with the depth noise off and on (the task schema's default model, 320 x 240 cameras as
``rpo eval multistep`` uses). After each phase the script reads, through the
backend's ``contact_force`` and the robot's forward kinematics, each palm's summed normal
force on the object and how far the object has turned (deg) and moved (cm) in that palm's
frame since the end of the press. Printed per problem: the outcome, the weaker palm's force
after the press and the turn in the palms by the end of the carry; then, per noise setting,
the misses split by whether the weaker palm held the object by more than the compliance's
1 N (``--weak-n``).

    python benchmarks/grip_slip.py --skill grasp_reorient --sampler gat_cvae --objects 10
    python benchmarks/grip_slip.py --skill pick_place --sampler heuristic --objects 4 --no-noise
    python benchmarks/grip_slip.py --set guarded_press=true
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from rpo_framework.errors import RpoError
from rpo_framework.evaluation.single_step import problems
from rpo_framework.geometry import geodesic_angle, invert
from rpo_framework.registry import get_registry
from rpo_framework.robot import palm_name
from rpo_framework.trial import attempt, single_skill_task, skill_scene
from rpo_framework.yaml_input import apply_overrides


class PhaseLog:
    """Wraps a palm skill's ``_run_phase`` to record, after each phase, each
    palm's normal force on the object and the object's pose in that palm's frame."""

    def __init__(self, skill, backend):
        self.skill, self.backend, self.rows = skill, backend, []
        self._run = skill._run_phase
        skill._run_phase = self._logged

    def _palm_pose(self, arm: str) -> np.ndarray:
        robot = self.backend.robot
        q = np.asarray(self.backend.robot_configuration(), float)
        return robot.fk(arm, q[robot.arm_slice(arm)])

    def _logged(self, backend, seg, q, label, counts):
        self._run(backend, seg, q, label, counts)
        T_o = backend.object_pose()
        row = {"phase": seg.label}
        for arm in self.skill.arms:
            row[arm] = (backend.contact_force(palm_name(arm), "object"), invert(self._palm_pose(arm)) @ T_o)
        self.rows.append(row)

    def summary(self) -> dict:
        """``force_after_press`` (the weaker palm's N), ``turn_deg`` / ``shift_cm`` (the
        largest of the palms', by the end of the carry, relative to the end of the press)."""
        press = next((r for r in self.rows if r["phase"] == "press"), None)
        carry = [r for r in self.rows if r["phase"] in ("lift", "carry")]
        if press is None or not carry:
            return {}
        arms = self.skill.arms
        end = carry[-1]
        turn = max(float(np.degrees(geodesic_angle(press[a][1][:3, :3], end[a][1][:3, :3]))) for a in arms)
        shift = max(float(100 * np.linalg.norm(end[a][1][:3, 3] - press[a][1][:3, 3])) for a in arms)
        return {"force_after_press": min(press[a][0] for a in arms), "forces": [round(press[a][0], 1) for a in arms],
                "turn_deg": turn, "shift_cm": shift}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skill", default="grasp_reorient", help="a lifting palm skill (grasp_reorient, pick_place)")
    ap.add_argument("--sampler", default="gat_cvae")
    ap.add_argument("--objects", type=int, default=6, help="cuboids (2 start poses each)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--no-noise", action="store_true", help="only the noise-free cloud")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a skill setting (YAML value), e.g. --set guarded_press=true; repeatable")
    ap.add_argument("--weak-n", type=float, default=1.5,
                    help="N: a palm pressing less holds the object by the wrist compliance only")
    args = ap.parse_args()
    try:
        extra = apply_overrides({}, args.set)
    except RpoError as exc:
        raise SystemExit(str(exc)) from None
    reg = get_registry()
    stats = {noise: {"executed": 0, "reached": 0, "weak": 0, "weak_missed": 0, "firm_missed": 0}
             for noise in ((False,) if args.no_noise else (False, True))}
    for k, p in enumerate(problems(args.skill, objects=args.objects, poses=2, seed=args.seed)):
        for noise in stats:
            skill = reg.create("skill", args.skill, **extra)
            sampler = reg.create("sampler", args.sampler)
            task = single_skill_task(args.skill, p.size, p.start, sampler=args.sampler)
            task["perception"] = {"width": 320, "height": 240, "noise": {"enabled": noise}}
            with skill_scene(task, seed=p.backend_seed, registry=reg, root_id=k + 1) as sc:
                log = PhaseLog(skill, sc.backend)
                trial = attempt(skill, sampler, sc.cloud, sc.backend, sc.context(np.random.default_rng(p.sampler_seed)), 15)
                tag = f"problem {k:2d} noise {'on ' if noise else 'off'}"
                ex = trial.execution
                g = log.summary()
                if ex is None or not g:
                    print(f"{tag}: no feasible proposal" if ex is None else f"{tag}: no press phase", flush=True)
                    continue
                cm, deg = ex.error
                s = stats[noise]
                weak = g["force_after_press"] < args.weak_n
                s["executed"] += 1
                s["reached"] += ex.reached()
                s["weak"] += weak
                if not ex.reached():
                    s["weak_missed" if weak else "firm_missed"] += 1
                print(f"{tag}: {'reached' if ex.reached() else 'MISSED '} {cm:5.1f} cm / {deg:5.1f} deg; palm forces "
                      f"after the press {g['forces']} N; turned {g['turn_deg']:5.1f} deg / moved {g['shift_cm']:4.1f} cm "
                      "in the palms by the end of the carry", flush=True)
    for noise, s in stats.items():
        if s["executed"]:
            print(f"noise {'on ' if noise else 'off'}: reached {s['reached']}/{s['executed']}; weaker palm under "
                  f"{args.weak_n:g} N after the press in {s['weak']}; misses: {s['weak_missed']} with a weak palm, "
                  f"{s['firm_missed']} with both pressing")


if __name__ == "__main__":
    main()
