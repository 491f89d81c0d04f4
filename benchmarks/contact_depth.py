#!/usr/bin/env python
"""How far refined contacts are from the true faces, with and without depth noise, and how
the execution depends on the press.

For the single-step problems of ``rpo eval single-step`` (its cuboids and start poses,
``--seed``), a sampler proposes 15 parameter sets, the first feasible one is refined
(``PalmSkill.contact_poses``) and executed, each with the depth noise off and on (the task
schema's default model, 320 x 240 cameras as ``rpo eval multistep`` uses). Printed per
problem: whether the object reached its subgoal (3 cm / 20 deg), the error, whether the
palms kept contact, and each refined contact's offset from the true face along the palm
normal in mm (+: in front of the face, the palm presses less; -: behind it, the palm
presses more); then per setting the offsets' mean, standard deviation and extremes, and
the palm normals' angle to the true face. ``--press-depth`` repeats every execution for
several ``press_depth`` settings of the skill (docs/evaluation.md: the press window).

    python benchmarks/contact_depth.py --skill grasp_reorient --sampler heuristic
    python benchmarks/contact_depth.py --skill pull_right --sampler gat_cvae --objects 6
    python benchmarks/contact_depth.py --skill grasp_reorient --no-noise --press-depth 0,0.001,0.002 --objects 4
    python benchmarks/contact_depth.py --skill grasp_reorient --set guarded_press=true
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from rpo_framework.errors import RpoError
from rpo_framework.evaluation.single_step import problems
from rpo_framework.geometry import invert
from rpo_framework.registry import get_registry
from rpo_framework.trial import attempt, single_skill_task, skill_scene
from rpo_framework.yaml_input import apply_overrides


def face_offsets(contacts: dict, before: np.ndarray, size: np.ndarray) -> tuple[dict, list]:
    """Each contact's offset (mm) from the true box face its palm normal points out of, and
    the angle (deg) between the palm normal and that face's normal."""
    T_ob, half = invert(before), size / 2
    offsets, angles = {}, []
    for arm, T in contacts.items():
        q = (T_ob @ np.r_[T[:3, 3], 1.0])[:3]
        n = T_ob[:3, :3] @ T[:3, 1]
        ax = int(np.argmax(np.abs(n)))
        offsets[arm] = round(float(1000.0 * (abs(q[ax]) - half[ax])), 2)
        angles.append(float(np.degrees(np.arccos(min(1.0, abs(n[ax]))))))
    return offsets, angles


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skill", default="grasp_reorient")
    ap.add_argument("--sampler", default="heuristic")
    ap.add_argument("--objects", type=int, default=6, help="cuboids (2 start poses each)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--no-noise", action="store_true", help="only the noise-free cloud")
    ap.add_argument("--press-depth", default="", help="comma-separated press_depth values (m) to execute with")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a skill setting (YAML value), e.g. --set guarded_press=true; repeatable")
    ap.add_argument("--sampler-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a sampler setting (YAML value), e.g. --sampler-set level_deg=3; repeatable")
    args = ap.parse_args()
    try:
        extra, sampler_extra = apply_overrides({}, args.set), apply_overrides({}, args.sampler_set)
    except RpoError as exc:
        raise SystemExit(str(exc)) from None
    reg = get_registry()
    depths = [float(x) for x in args.press_depth.split(",") if x] or [None]
    settings = [(noise, d) for noise in ((False,) if args.no_noise else (False, True)) for d in depths]
    stats = {k: {"reached": 0, "executed": 0, "offsets": [], "angles": []} for k in settings}
    for k, p in enumerate(problems(args.skill, objects=args.objects, poses=2, seed=args.seed)):
        for noise, depth in settings:
            skill = reg.create("skill", args.skill, **extra, **({} if depth is None else {"press_depth": depth}))
            sampler = reg.create("sampler", args.sampler, **sampler_extra)
            task = single_skill_task(args.skill, p.size, p.start, sampler=args.sampler)
            task["perception"] = {"width": 320, "height": 240, "noise": {"enabled": noise}}
            with skill_scene(task, seed=p.backend_seed, registry=reg, root_id=k + 1) as sc:
                trial = attempt(skill, sampler, sc.cloud, sc.backend, sc.context(np.random.default_rng(p.sampler_seed)), 15)
                ex = trial.execution
                tag = f"problem {k:2d} noise {'on ' if noise else 'off'}" + ("" if depth is None else f" press {1000 * depth:g} mm")
                if ex is None:
                    print(f"{tag}: no feasible proposal", flush=True)
                    continue
                offsets, angles = face_offsets(skill.contact_poses(ex.params, sc.cloud), ex.before, np.asarray(p.size))
                cm, deg = ex.error
                s = stats[(noise, depth)]
                s["executed"] += 1
                s["reached"] += ex.reached()
                s["offsets"] += list(offsets.values())
                s["angles"] += angles
                print(f"{tag}: {'reached' if ex.reached() else 'MISSED '} {cm:5.1f} cm / {deg:5.1f} deg, contact "
                      f"{'kept' if ex.result.contact_kept else 'lost'}, offsets mm {offsets}", flush=True)
    for (noise, depth), s in stats.items():
        if not s["executed"]:
            continue
        o, a = np.array(s["offsets"]), np.array(s["angles"])
        print(f"noise {'on ' if noise else 'off'}" + ("" if depth is None else f", press {1000 * depth:g} mm")
              + f": reached {s['reached']}/{s['executed']}; contact offset mm mean {o.mean():.2f} sd {o.std():.2f} "
              f"min {o.min():.2f} max {o.max():.2f}; palm normal off its face deg median {np.median(a):.2f} "
              f"max {a.max():.2f}")


if __name__ == "__main__":
    main()
