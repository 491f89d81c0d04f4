"""Timings of a simulator backend on this machine (medians after warm-up).

    python benchmarks/backend.py [--backend pybullet] [--repeats N]

Measures observe() (four cameras at 640x480 and 320x240), one full-robot collision check,
one verified IK call (cold from home, and seeded along a cartesian path), one OMPL transit
plan around a shelf standing between the start and goal palm poses, and one second of
simulated execution. Goals: collision <= 0.2 ms, IK <= 1 ms, observe <= 0.15 s at 320x240
and <= 0.4 s at 640x480, transit <= 0.3 s.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
try:
    import rpo_framework  # noqa: F401
except ImportError:  # not installed: run from the source tree
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from rpo_framework.geometry import make_transform  # noqa: E402
from rpo_framework.interfaces import JointTrajectory  # noqa: E402
from rpo_framework.task import parse_task  # noqa: E402


def _backend_class(name: str) -> type:
    from rpo_framework.registry import get_registry

    registry = get_registry()
    if registry.has("backend", name):
        return registry.get("backend", name)
    import importlib

    module = importlib.import_module(f"rpo_plugins.backends.{name}_backend")
    return next(c for c in module.rpo_register_backends() if c.name == name)


def _task(width: int = 640, height: int = 480, shelf: bool = False) -> dict:
    surfaces = [{"name": "table", "kind": "table"}]
    if shelf:
        surfaces.append({"name": "shelf", "size": [0.06, 0.06, 0.2], "top": [0.38, -0.2, 0.3]})
    return {
        "name": "benchmark",
        "surfaces": surfaces,
        "object": {"shape": {"type": "cuboid", "size": [0.06, 0.08, 0.05]},
                   "start": {"surface": "table", "xy": [0.42, 0.15] if shelf else [0.42, -0.15]}},
        "goal": {"relative": {"xyz": [-0.1, 0.0, 0.0]}},
        "skeleton": ["pull_right"],
        "perception": {"width": width, "height": height},
    }


def palm_down(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    z_axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    y_axis = np.array([0.0, 0.0, 1.0])
    return make_transform(np.stack([np.cross(y_axis, z_axis), y_axis, z_axis], axis=1), [x, y, z])


def _median(fn, n: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _build(cls, raw: dict):
    task = parse_task(raw)
    backend = cls(**task.backend_settings)
    backend.build_scene(task)
    return backend


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--repeats", type=int, default=1, help="scale the number of timed calls")
    args = ap.parse_args(argv)
    cls = _backend_class(args.backend)
    r = max(1, args.repeats)
    rows: list[tuple[str, float, str, float]] = []

    t = time.perf_counter()
    backend = _build(cls, _task())
    rows.append(("build_scene (cuboid on the table)", time.perf_counter() - t, "s", float("nan")))
    rows.append(("observe, 4 cameras 640x480", _median(backend.observe, 5 * r), "s", 0.4))
    small = _build(cls, _task(320, 240))
    rows.append(("observe, 4 cameras 320x240", _median(small.observe, 10 * r), "s", 0.15))
    small.close()

    robot = backend.robot
    rng = np.random.default_rng(0)
    q_home = robot.home()
    q_near = robot.home()
    q_near[7:] = robot.ik("right", palm_down(0.42, -0.15, 0.155, np.radians(60)))  # palm just above the box
    for label, q0 in (("home", q_home), ("palm over the object", q_near)):
        qs = [q0 + rng.normal(0, 1e-4, 14) for _ in range(2000 * r)]
        it = iter(qs)
        rows.append((f"collision check, full robot ({label})",
                     _median(lambda: robot.in_collision(next(it)), len(qs) - 10, warmup=10), "ms", 0.2))

    targets = [palm_down(x, y, z, yaw) for x in np.linspace(0.25, 0.5, 5) for y in np.linspace(-0.35, -0.02, 4)
               for z in (0.15, 0.22, 0.3) for yaw in (0.0, np.radians(60))]
    it_t = iter(targets * r)
    rows.append(("verified IK, cold (seeded from home)",
                 _median(lambda: robot.ik("right", next(it_t)), len(targets) * r - 2, warmup=2), "ms", 1.0))
    q = robot.ik("right", palm_down(0.3, -0.2, 0.2, np.radians(60)))
    path = [palm_down(0.3 + 0.002 * k, -0.2, 0.2, np.radians(60)) for k in range(100)]
    state = {"q": q, "k": 0}

    def seeded():
        state["q"] = robot.ik("right", path[state["k"] % len(path)], state["q"])
        state["k"] += 1

    rows.append(("verified IK, seeded (2 mm cartesian steps)", _median(seeded, 99, warmup=0), "ms", 1.0))
    rows.append(("FK of the tip", _median(lambda: robot.fk("right", q_home[7:] + rng.normal(0, 1e-3, 7)), 500), "ms",
                 float("nan")))

    shelf = _build(cls, _task(shelf=True))
    sr = shelf.robot
    q_a, q_b = sr.home(), sr.home()
    q_a[7:] = sr.ik("right", palm_down(0.26, -0.2, 0.18, np.radians(60)))
    q_b[7:] = sr.ik("right", palm_down(0.50, -0.2, 0.18, np.radians(60)))
    plans = []

    def transit():
        plans.append(sr.plan_transit("right", q_a, q_b, timeout=5.0))

    rows.append(("OMPL transit around a shelf (right arm)", _median(transit, 10 * r), "s", 0.3))
    found = sum(p is not None for p in plans)
    free = sum(p is not None and not sr.path_in_collision(p) for p in plans)
    shelf.close()

    # Execution: 5 s of motion between two palm poses above the table.
    q_from, q_to = robot.home(), robot.home()
    q_from[7:] = robot.ik("right", palm_down(0.3, -0.3, 0.25, np.radians(60)))
    q_to[7:] = robot.ik("right", palm_down(0.45, -0.3, 0.25, np.radians(60)), q_from[7:])
    traj = JointTrajectory(np.linspace(q_from, q_to, 126), dt=0.04)

    def run():
        backend.reset(0)
        backend.set_robot_configuration(q_from)
        backend.execute(traj)

    sim_seconds = 125 * 0.04
    rows.append(("execution, per simulated second", _median(run, 3 * r) / sim_seconds, "s", float("nan")))
    backend.close()

    print(f"backend: {args.backend}")
    for name, value, unit, goal in rows:
        shown = value * 1000 if unit == "ms" else value
        goal_txt = "" if np.isnan(goal) else f"  (goal <= {goal:g} {unit}: {'ok' if shown <= goal else 'MISSED'})"
        print(f"  {name:<50s} {shown:9.3f} {unit}{goal_txt}")
    print(f"  transit plans found {found}/{len(plans)}, collision-free when checked: {free}/{len(plans)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
