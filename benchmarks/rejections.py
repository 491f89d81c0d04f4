#!/usr/bin/env python
"""Why the planner's samples are rejected: the reasons FeasibleMotion gives, per skill.

Each Table 1 problem of ``--skeleton`` (seeds ``--seeds``) is planned, not executed, with
``--sampler`` at the benchmark's budget; every call of a palm skill's ``feasible`` is
counted by its reason, with the numbers in the reason blanked out so that alike reasons
add up (``OK``: feasible). Printed: each problem's plan found and samples, then the most
common reasons over all problems. This is how the dead ends of G->P were found (most of
the last pull's rejections were "subgoal is not planar"; docs/evaluation.md).

    python benchmarks/rejections.py --skeleton GP --sampler gat_cvae --seeds 1000-1014
    python benchmarks/rejections.py --skeleton PGP --sampler heuristic --seeds 1000-1009 --top 30
"""

from __future__ import annotations

import argparse
from collections import Counter

from skills import reason_key  # benchmarks/skills.py: the numbers of a reason blanked out


def seed_range(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skeleton", default="GP", help="PG, GP or PGP (default GP)")
    ap.add_argument("--sampler", default="gat_cvae", help="sampler plugin (default gat_cvae)")
    ap.add_argument("--seeds", default="1000-1014", help="problem seeds, e.g. 1000-1014 (default)")
    ap.add_argument("--budget-s", type=float, default=60.0, help="planning budget per problem (default 60)")
    ap.add_argument("--top", type=int, default=20, help="reasons printed (default 20)")
    args = ap.parse_args(argv)

    from rpo_framework import api
    from rpo_framework.evaluation.problems import random_problem
    from rpo_framework.skills_base import PalmSkill
    from rpo_framework.task import parse_task

    reasons: Counter = Counter()
    feasible = PalmSkill.feasible

    def counted(self, params, cloud, backend, object_pose=None):
        f = feasible(self, params, cloud, backend, object_pose)
        why = "OK" if f.ok else reason_key(f.reason)
        reasons[(self.name, why)] += 1
        return f

    PalmSkill.feasible = counted
    for seed in seed_range(args.seeds):
        problem = random_problem(args.skeleton, seed, "cuboid", None)
        task = parse_task(problem.task_dict(args.sampler, args.budget_s, "pybullet", {}, noise=False),
                          source=f"problem {args.skeleton} {seed}")
        run = api.plan(task, seed=seed)
        print(f"{seed}: plan {'found' if run.found else 'not found'}, {run.as_dict().get('samples')} samples", flush=True)
    print(f"\nfeasibility checks by skill and reason ({args.skeleton}, {args.sampler}, seeds {args.seeds}):")
    for (skill, why), n in reasons.most_common(args.top):
        print(f"{n:7d}  {skill:16s} {why}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
