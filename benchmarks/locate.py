#!/usr/bin/env python
"""How often the execution's re-observation tells a step that worked from one that did not.

After each step, ``Session.execute`` locates the object among two guesses: where the step
should have left it and where it started (``rpo_framework.session.locate``). This script
stages both cases for a quarter-turn tip, the motion a grasp-reorient makes and the one a
near-cube hides best: for each of ``--objects`` random cuboids of Table 1 (sides 5-9 cm)
on the table, the root cloud is observed, the planned result is the box tipped a quarter
turn about a horizontal axis, and the box is then put (in physics, then settled)

* **A**: where the tip should have left it, shifted up to 4 cm and turned up to 6 deg, or
* **B**: where it started, shifted and turned the same way (the step did nothing).

Printed: per case, how often ``locate`` chose the right guess, and the same for a rule
that picks by ICP fitness and inlier RMSE (the partial views bias it to the guess that
shows the same faces as the seen cloud), with and without the depth noise.

    python benchmarks/locate.py                  # 16 objects, noise on and off
    python benchmarks/locate.py --objects 4 --noise on
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial.transform import Rotation

from rpo_framework.evaluation.problems import random_problem
from rpo_framework.geometry import invert
from rpo_framework.interfaces import CloudState
from rpo_framework.registry import get_registry
from rpo_framework.session import cloud_offset, locate
from rpo_framework.task import parse_task


def _rmse_rule(after: CloudState, before: CloudState, seen: np.ndarray) -> bool:
    """True when ICP fit alone picks ``after``: ``before`` only with a fitness 0.05 higher,
    or an inlier RMSE below 0.8 of ``after``'s at a similar fitness."""
    fa, fb = cloud_offset(after.points, seen, fit=True), cloud_offset(before.points, seen, fit=True)
    return not (fb[3] > fa[3] + 0.05 or (fb[3] >= fa[3] - 0.05 and fb[4] < 0.8 * fa[4]))


def run(objects: int, noise: bool, seed: int) -> dict[str, int]:
    reg = get_registry()
    right = {"A locate": 0, "B locate": 0, "A fit": 0, "B fit": 0}
    for s in range(seed, seed + objects):
        prob = random_problem("PG", s, "cuboid", None)
        task = parse_task(prob.task_dict("heuristic", 60.0, "pybullet", {}, noise=noise), source=f"object {s}")
        be = reg.create("backend", "pybullet")
        try:
            be.build_scene(task)
            be.reset(s)
            T0 = be.object_pose()
            root = CloudState.from_observation(be.observe(), root_id=0, surface="table")
            size = np.array(task.object.shape.size)
            rng = np.random.default_rng(s)
            Tt = T0.copy()
            axis = "xy"[s % 2]
            Tt[:3, :3] = Rotation.from_euler(axis, np.pi / 2 * (1 if s % 3 else -1)).as_matrix() @ T0[:3, :3]
            Tt[2, 3] = T0[2, 3] - (np.abs(T0[:3, :3]) @ size / 2)[2] + (np.abs(Tt[:3, :3]) @ size / 2)[2]
            after = root.transformed(Tt @ invert(T0), surface="table")
            for case, T in (("A", Tt), ("B", T0)):
                Tn = T.copy()
                Tn[:2, 3] += rng.uniform(-0.04, 0.04, 2)
                Tn[:3, :3] = Rotation.from_euler("z", rng.uniform(-0.1, 0.1)).as_matrix() @ Tn[:3, :3]
                be.set_object_pose(Tn)
                be.step(0.3)
                seen = CloudState.from_observation(be.observe(), root_id=1, surface="table").points
                chosen, *_ = locate([after, root], seen)
                right[f"{case} locate"] += (chosen is after) == (case == "A")
                right[f"{case} fit"] += _rmse_rule(after, root, seen) == (case == "A")
        finally:
            be.close()
    return right


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", type=int, default=16)
    ap.add_argument("--noise", choices=("on", "off", "both"), default="both")
    ap.add_argument("--seed", type=int, default=3000, help="first object seed")
    a = ap.parse_args()
    for noise in {"on": [True], "off": [False], "both": [True, False]}[a.noise]:
        t0 = time.perf_counter()
        r = run(a.objects, noise, a.seed)
        n = a.objects
        print(f"depth noise {'on' if noise else 'off'}, {n} objects ({time.perf_counter() - t0:.0f} s): "
              f"locate right {r['A locate']}/{n} (tipped) + {r['B locate']}/{n} (stayed) = "
              f"{r['A locate'] + r['B locate']}/{2 * n}; ICP fit and RMSE alone {r['A fit']}/{n} + {r['B fit']}/{n} = "
              f"{r['A fit'] + r['B fit']}/{2 * n}")


if __name__ == "__main__":
    main()
