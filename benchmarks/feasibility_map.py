#!/usr/bin/env python
"""Feasibility map: which face-down transitions one grasp-reorient can do on this robot.

For each cuboid size (``--sizes``, each ``AxBxC`` in centimetres; one number is a cube) and
each of the six faces it can rest on, the box is put at ``--placements`` random placements
in the reorient region (x 0.30-0.44 m, |y| <= 0.10 m, any yaw). For each of the five other
faces, the grasp-reorient subgoal that puts that face down (a quarter turn, or a half turn
for the opposite face, about a horizontal grasp axis, then a random yaw and a place position
in the oracle's ``place_region``) is fixed, and the privileged ``oracle`` sampler draws
``--samples`` contact pairs for it (palm angles over the full circle, kept when they clear
the table and the arm reaches them); each is checked with FeasibleMotion, and up to
``--executions`` feasible ones per cell are executed in physics.

Printed per size: a 6 x 6 table (rows: the face down at the start, columns: the face down
at the goal) of the share of proposals that pass FeasibleMotion, with the execution
successes in brackets, and for every transition that never passed, the check that rejected
its proposals most often. Faces are named by the box's body axis that points down:
``+x`` means the box's +x face is on the table.

    python benchmarks/feasibility_map.py                          # 5, 7, 9 cm cubes and a 5x7x9 box
    python benchmarks/feasibility_map.py --sizes 7 --placements 1 --samples 5 --executions 0
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from rpo_framework.geometry import FACE_DOWN_RPY, make_transform, rotation_about, rotation_between, rpy_to_matrix

#: The body axis each resting pose of FACE_DOWN_RPY puts down, by name.
AXES = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0), "+z": (2, 1.0), "-z": (2, -1.0)}
REGION_X, REGION_Y = (0.30, 0.44), (-0.10, 0.10)


def face_down(R: np.ndarray) -> str:
    """The name of the body axis that ``R`` (body to world) points most nearly down."""
    down = R.T @ np.array([0.0, 0.0, -1.0])
    a = int(np.argmax(np.abs(down)))
    return f"{'+' if down[a] > 0 else '-'}{'xyz'[a]}"


def rest_rpys() -> dict[str, tuple]:
    """The resting roll-pitch-yaw (degrees, of FACE_DOWN_RPY) of each face that can be down."""
    return {face_down(rpy_to_matrix(np.radians(rpy))): rpy for rpy in FACE_DOWN_RPY}


def make_task(size, xy, yaw_deg, rpy, backend: str):
    from rpo_framework.task import parse_task

    return parse_task({
        "name": "feasibility-map", "backend": backend,
        "object": {"shape": {"type": "cuboid", "size": [float(v) for v in size]},
                   "start": {"surface": "table", "xy": [float(v) for v in xy], "yaw_deg": float(yaw_deg),
                             "rpy_deg": [float(v) for v in rpy]}},
        "goal": {"relative": {"xyz": [0, 0, 0]}},
        "skeleton": ["grasp_reorient"],
        "perception": {"width": 320, "height": 240},
    })


def subgoal(T_obj: np.ndarray, size: np.ndarray, target: str, rng, place_region, table_z: float) -> np.ndarray:
    """A world-frame T_o that puts the body face ``target`` down: about a horizontal body
    axis (a half turn for the opposite face, drawn among the two horizontal axes), then a
    random yaw, at a random place position."""
    R = T_obj[:3, :3]
    axis, sign = AXES[target]
    n_world = sign * R[:, axis]
    if n_world[2] > 0.9:  # the top face: a flip about one of the horizontal body axes
        horiz = [a for a in range(3) if abs(R[2, a]) < 0.5]
        R_rel = rotation_about(R[:, horiz[int(rng.integers(len(horiz)))]], np.pi)
    else:
        R_rel = rotation_between(n_world, np.array([0.0, 0.0, -1.0]))
    R_rel = rotation_about([0, 0, 1], rng.uniform(-np.pi, np.pi)) @ R_rel
    (x0, x1), (y0, y1) = place_region
    c = T_obj[:3, 3]
    half = np.asarray(size) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    z = table_z + 0.001 - ((R_rel @ R) @ corners.T)[2].min()
    c_new = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), z])
    return make_transform(R_rel, c_new - R_rel @ c)


def parse_size(text: str) -> np.ndarray:
    parts = [float(v) for v in text.lower().split("x")]
    if len(parts) == 1:
        parts *= 3
    if len(parts) != 3 or min(parts) <= 0:
        raise SystemExit(f"--sizes: {text!r} is not AxBxC in cm (or one number for a cube)")
    return np.array(parts) / 100.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--sizes", default="5,7,9,5x7x9", help="comma-separated sizes in cm: AxBxC, or A for a cube")
    ap.add_argument("--placements", type=int, default=2, help="random placements per start face")
    ap.add_argument("--samples", type=int, default=6, help="oracle contact pairs per transition and placement")
    ap.add_argument("--executions", type=int, default=1, help="feasible proposals executed per transition")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)

    from rpo_framework.interfaces import CloudState, SampleContext
    from rpo_framework.registry import get_registry

    reg = get_registry()
    skill = reg.create("skill", "grasp_reorient")
    sampler = reg.create("sampler", "oracle")
    rng = np.random.default_rng(a.seed)
    rests = rest_rpys()
    faces = list(AXES)
    t0 = time.perf_counter()
    print(f"grasp-reorient feasibility map, backend {a.backend}: {a.placements} placements x {a.samples} oracle "
          f"samples per transition, up to {a.executions} executions per transition")
    for size_text in a.sizes.split(","):
        size = parse_size(size_text.strip())
        feas = {(f, g): [0, 0] for f in faces for g in faces}
        execs = {(f, g): [0, 0] for f in faces for g in faces}
        why: dict[tuple[str, str], Counter] = {(f, g): Counter() for f in faces for g in faces}
        for f in faces:
            for k in range(a.placements):
                xy = [rng.uniform(*REGION_X), rng.uniform(*REGION_Y)]
                task = make_task(size, xy, rng.uniform(-180, 180), rests[f], a.backend)
                backend = reg.create("backend", a.backend)
                start = None
                try:
                    backend.build_scene(task)
                    obs = backend.observe()
                    cloud = CloudState.from_observation(obs, root_id=k, surface="table")
                    surfaces = backend.surfaces()
                    start = backend.snapshot()
                    T_obj = backend.object_pose()
                    actual = face_down(T_obj[:3, :3])
                    for g in faces:
                        if g == actual:
                            continue
                        T_o = subgoal(T_obj, size, g, rng, sampler.settings["place_region"], surfaces["table"].top_z)
                        ctx = SampleContext(step=0, last=True, rng=rng, surfaces=surfaces,
                                            surface_points=obs.surface_points, backend=backend, fixed_subgoal=T_o)
                        sampler.rejections.clear()
                        props = sampler.sample(cloud, skill, ctx, a.samples)
                        cell = (actual, g)
                        feas[cell][1] += a.samples
                        if len(props) < a.samples:  # the oracle found no contacts: its checks say why
                            top = "; ".join(f"{r} x{n}" for r, n in sampler.rejections.most_common(2))
                            why[cell][f"no contacts (oracle redraws: {top or 'none'})"] += a.samples - len(props)
                        for p in props:
                            res = skill.feasible(p, cloud, backend)
                            if res.ok:
                                feas[cell][0] += 1
                                if execs[cell][1] < a.executions:
                                    backend.restore(start)
                                    out = skill.execute(p, cloud, backend, res)
                                    execs[cell][1] += 1
                                    execs[cell][0] += int(out.ok)
                                    backend.restore(start)
                            else:
                                why[cell][re.sub(r"-?\d+(\.\d+)?", "#", res.reason)] += 1
                finally:
                    del start
                    backend.close()
            print(f"  {size_text}: start face {f} done ({time.perf_counter() - t0:.0f} s)", flush=True)
        print(f"\ncuboid {size_text} cm ({' x '.join(f'{100 * v:.0f}' for v in size)}): feasible share "
              f"[executions ok/run]; rows: face down at the start, columns: face down at the goal")
        print("start\\goal " + "".join(f"{g:>14}" for g in faces))
        for f in faces:
            row = []
            for g in faces:
                if f == g:
                    row.append(f"{'-':>14}")
                    continue
                n_ok, n = feas[(f, g)]
                e_ok, e_n = execs[(f, g)]
                row.append(f"{(100 * n_ok / n if n else float('nan')):>6.0f}% [{e_ok}/{e_n}]".rjust(14))
            print(f"{f:<11}" + "".join(row))
        never = [(c, why[c]) for c in feas if c[0] != c[1] and feas[c][1] and feas[c][0] == 0]
        if never:
            print("never feasible (most frequent rejection):")
            for (f, g), counter in never:
                flip = AXES[f][0] == AXES[g][0]
                reason, count = counter.most_common(1)[0]
                print(f"  {f} -> {g} ({'180' if flip else '90'} deg): {count} of {feas[(f, g)][1]}: {reason}")
        else:
            print("every transition was feasible for some placement")
        print()
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
