#!/usr/bin/env python
"""Single-skill benchmark: FeasibleMotion rate, execution success and timing per skill.

Random cuboids (sides uniform in ``--size-min``..``--size-max``, default 5-10 cm; mass
0.2 kg, friction 0.5 as in the task defaults) rest on the table on a random face, with a
random yaw, at a random position in front of the robot (x 0.30-0.45 m, y -0.15-0.15 m).
For every cuboid x start pose x skill, the privileged ``oracle`` sampler proposes
``--samples`` parameter sets (subgoal + contacts), each is checked with the skill's
two-stage FeasibleMotion, and up to ``--executions`` feasible ones are executed in physics
(the world is restored between them). A success moves the object to the requested pose
within 3 cm and 20 degrees.

Reported per skill: the fraction of samples that pass FeasibleMotion, the execution
success rate among executed feasible samples (with a 95% Wilson interval), how often the
palms kept contact, the mean pose error of executions, and median times of one
feasibility check and of one execution. Where the proposals say their kind
(``info["turn"]``: a grasp-reorient's flip, keep, quarter turn), the same counts follow
per kind. ``--reasons N`` adds each skill's N most common rejection reasons (the
check's own words, numbers replaced by ``#``, so that "carry: right waypoint #/# has no
IK solution" is counted as one reason).

    python benchmarks/skills.py                       # 20 cuboids x 5 poses, all skills
    python benchmarks/skills.py --executions 0 --reasons 8   # feasible shares and why the rest fail
    python benchmarks/skills.py --cuboids 5 --poses 2 --skills pull_right,grasp_reorient
    python benchmarks/skills.py --skill-set "grasp_reorient.carry_offsets=[[0,0,0],[0,0.1,0]]"
    python benchmarks/skills.py --skills grasp_reorient --sampler-set carry_check=0   # oracle settings
"""

from __future__ import annotations

import argparse
import collections
import functools
import re
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from rpo_framework.evaluation.stats import wilson_interval as wilson
from rpo_framework.geometry import FACE_DOWN_RPY

SKILLS = ["pull_right", "pull_left", "push_right", "push_left", "grasp_reorient", "pick_place"]
START_X, START_Y = (0.30, 0.45), (-0.15, 0.15)


def reason_key(reason: str) -> str:
    """A rejection reason with its numbers replaced by ``#`` (waypoint indices, jump sizes),
    so that one kind of failure is counted once."""
    return re.sub(r"-?\d+(\.\d+)?", "#", reason or "").strip()


def make_task(size, xy, yaw_deg, rpy, backend: str):
    from rpo_framework.task import parse_task

    return parse_task({
        "name": "skill-benchmark", "backend": backend,
        "object": {"shape": {"type": "cuboid", "size": [float(v) for v in size]},
                   "start": {"surface": "table", "xy": [float(v) for v in xy], "yaw_deg": float(yaw_deg),
                             "rpy_deg": list(rpy)}},
        "goal": {"relative": {"xyz": [0, 0, 0]}},
        "skeleton": ["pull_right"],
        "perception": {"width": 320, "height": 240},
    })


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--cuboids", type=int, default=20)
    ap.add_argument("--poses", type=int, default=5, help="start poses per cuboid")
    ap.add_argument("--skills", default=",".join(SKILLS))
    ap.add_argument("--samples", type=int, default=10, help="oracle proposals per skill and start pose")
    ap.add_argument("--executions", type=int, default=1, help="feasible proposals executed per skill and start pose")
    ap.add_argument("--size-min", type=float, default=0.05)
    ap.add_argument("--size-max", type=float, default=0.10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--verbose", action="store_true", help="print every execution")
    ap.add_argument("--reasons", type=int, default=0, metavar="N",
                    help="print each skill's N most common rejection reasons")
    ap.add_argument("--skill-set", dest="skill_settings", action="append", default=[], metavar="SKILL.KEY=VALUE",
                    help="a skill setting (YAML value), e.g. --skill-set grasp_reorient.lift_height=0.1; repeatable")
    ap.add_argument("--sampler-set", dest="sampler_settings", action="append", default=[], metavar="KEY=VALUE",
                    help="an oracle setting (YAML value), e.g. --sampler-set carry_check=4; repeatable")
    a = ap.parse_args(argv)

    from rpo_framework.interfaces import CloudState, SampleContext
    from rpo_framework.registry import get_registry
    from rpo_framework.trial import attempt

    reg = get_registry()
    skills = [s.strip() for s in a.skills.split(",") if s.strip()]
    for s in skills:
        reg.get("skill", s)  # unknown names fail here, listing the known ones
    from rpo_framework.errors import RpoError
    from rpo_framework.yaml_input import apply_overrides

    overrides = apply_overrides({}, a.skill_settings)  # {skill: {key: value}}
    for name, value in overrides.items():
        if name not in skills or not isinstance(value, dict):
            raise SystemExit(f"--skill-set {name}: expected SKILL.KEY=VALUE with SKILL one of {', '.join(skills)}")
    try:
        skill_objs = {s: reg.create("skill", s, **overrides.get(s, {})) for s in skills}
    except RpoError as exc:
        raise SystemExit(f"--skill-set: {exc}") from None
    sampler_overrides = apply_overrides({}, a.sampler_settings)
    try:
        sampler = reg.create("sampler", "oracle", **sampler_overrides)
    except RpoError as exc:
        raise SystemExit(f"--sampler-set: {exc}") from None
    rng = np.random.default_rng(a.seed)
    stats = {s: {"samples": 0, "feasible": 0, "exec": 0, "ok": 0, "contact": 0, "cm": [], "deg": [],
                 "t_check": [], "t_exec": [], "modes": {}, "kinds": {},
                 "reasons": collections.Counter()} for s in skills}
    t0 = time.perf_counter()
    print(f"{a.cuboids} cuboids (sides {a.size_min:.2f}-{a.size_max:.2f} m) x {a.poses} start poses, "
          f"{a.samples} oracle samples per skill, backend {a.backend}"
          + (f", skill settings {overrides}" if overrides else "")
          + (f", oracle settings {sampler_overrides}" if sampler_overrides else ""))
    for i in range(a.cuboids):
        size = rng.uniform(a.size_min, a.size_max, 3)
        for j in range(a.poses):
            xy = [rng.uniform(*START_X), rng.uniform(*START_Y)]
            rpy = FACE_DOWN_RPY[int(rng.integers(6))]
            yaw = rng.uniform(-90, 90)
            task = make_task(size, xy, yaw, rpy, a.backend)
            backend = reg.create("backend", a.backend)
            start = None
            try:
                backend.build_scene(task)
                obs = backend.observe()
                cloud = CloudState.from_observation(obs, root_id=1000 * i + j, surface="table")
                surfaces = backend.surfaces()
                start = backend.snapshot()
                for name in skills:
                    sk, st = skill_objs[name], stats[name]
                    ctx = SampleContext(step=0, last=False, rng=rng, surfaces=surfaces,
                                        surface_points=obs.surface_points, backend=backend)
                    trial = attempt(sk, sampler, cloud, backend, ctx, a.samples, executions=a.executions,
                                    check_all=True, before_execution=functools.partial(backend.restore, start))
                    st["samples"] += a.samples
                    st["t_check"].extend(c.seconds for c in trial.checks)
                    for mode, count in trial.failures.items():
                        st["modes"][mode] = st["modes"].get(mode, 0) + count
                    st["modes"]["no_sample"] = st["modes"].get("no_sample", 0) + trial.missing
                    st["feasible"] += len(trial.feasible)
                    for c in trial.checks:  # per kind of proposal (a grasp-reorient's turn)
                        kind = st["kinds"].setdefault(c.params.info.get("turn"), [0, 0, 0, 0])
                        kind[0] += 1
                        kind[1] += int(c.feasibility.ok)
                        if not c.feasibility.ok:
                            st["reasons"][(c.params.info.get("turn"), reason_key(c.feasibility.reason))] += 1
                    for ex in trial.executions:
                        res = ex.result
                        st["t_exec"].append(ex.seconds)
                        st["exec"] += 1
                        st["ok"] += int(res.ok)
                        st["contact"] += int(res.contact_kept)
                        st["cm"].append(res.error_cm)
                        st["deg"].append(res.error_deg)
                        kind = st["kinds"][ex.params.info.get("turn")]
                        kind[2] += 1
                        kind[3] += int(res.ok)
                        if a.verbose or not res.ok:
                            print(f"  cuboid {i} pose {j} {name}: {'ok ' if res.ok else 'FAIL'} {res.error_cm:5.2f} cm "
                                  f"{res.error_deg:5.1f} deg contact {res.contact_kept} size {np.round(size, 3)} "
                                  f"rpy {rpy} {res.reason}")
                    backend.restore(start)
            finally:
                del start  # drop the snapshot before its backend closes (client ids are reused)
                backend.close()
        print(f"cuboid {i + 1}/{a.cuboids} done ({time.perf_counter() - t0:.0f} s)", flush=True)

    header = (f"{'skill':<16}{'feasible':>10}{'success':>10}{'95% CI':>16}{'contact':>9}{'error cm/deg':>15}"
              f"{'check ms':>10}{'exec s':>8}   rejections")
    print()
    print(header)
    print("-" * len(header))
    for name in skills:
        st = stats[name]
        fr = st["feasible"] / max(st["samples"], 1)
        sr = st["ok"] / st["exec"] if st["exec"] else float("nan")
        lo, hi = wilson(st["ok"], st["exec"])
        cr = st["contact"] / st["exec"] if st["exec"] else float("nan")
        # pose errors of executions that ran (a transit that finds no path has none)
        cm = np.nanmean(st["cm"]) if np.isfinite(st["cm"]).any() else float("nan")
        deg = np.nanmean(st["deg"]) if np.isfinite(st["deg"]).any() else float("nan")
        tc = 1e3 * np.median(st["t_check"]) if st["t_check"] else float("nan")
        te = np.median(st["t_exec"]) if st["t_exec"] else float("nan")
        modes = ", ".join(f"{k} {v}" for k, v in sorted(st["modes"].items()) if v)
        print(f"{name:<16}{100 * fr:>9.1f}%{100 * sr:>9.1f}%  [{100 * lo:5.1f}, {100 * hi:5.1f}]{100 * cr:>8.0f}%"
              f"{cm:>8.2f} /{deg:>5.1f}{tc:>10.1f}{te:>8.2f}   {modes}")
    for name in skills:  # skills whose proposals say their kind: the share of each
        kinds = {k: v for k, v in stats[name]["kinds"].items() if k is not None}
        if not kinds:
            continue
        print(f"\n{name} by kind of turn (proposals checked / feasible / executed / succeeded):")
        for k, (n, f, e, ok) in sorted(kinds.items()):
            print(f"  {k:<8}{n:>6} {f:>6} ({100 * f / max(n, 1):5.1f} %) {e:>5} {ok:>5}"
                  + (f" ({100 * ok / e:5.1f} %)" if e else ""))
    if a.reasons:
        for name in skills:
            reasons = stats[name]["reasons"]
            if not reasons:
                continue
            total = sum(reasons.values())
            print(f"\n{name}: the {min(a.reasons, len(reasons))} most common of {total} rejections "
                  "(kind of proposal, reason):")
            for (kind, why), count in reasons.most_common(a.reasons):
                print(f"  {count:>6} ({100 * count / total:4.1f} %)  {kind or '':<8}{why}")
    print(f"\n{sum(s['exec'] for s in stats.values())} executions, wall time {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
