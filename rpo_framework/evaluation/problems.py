"""Random planning problems on novel cuboids, as in the paper's multi-step protocol.

Cuboid sides are drawn uniformly from ``SIZE_RANGE`` (metres). A problem is a start stable
pose (a random face down, a random yaw, a position in the start region of the skeleton)
and a goal stable pose (for skeletons with grasp-reorient, a different face down) in the
goal region; both lie in the front half of the table, where both arms reach.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..geometry import FACE_DOWN_RPY

#: Side lengths of the random cuboids (metres): novel objects for the benchmark.
SIZE_RANGE = (0.05, 0.09)

#: Regions (x range, y range) of the table in front of the robot.
REORIENT_REGION = ((0.33, 0.42), (-0.08, 0.08))
PULL_REGION = ((0.28, 0.48), (-0.25, 0.1))


SKELETONS = {
    "PG": ["pull_right", "grasp_reorient"],
    "GP": ["grasp_reorient", "pull_right"],
    "PGP": ["pull_right", "grasp_reorient", "pull_right"],
}


@dataclass
class Problem:
    skeleton: str
    size: list[float]
    start: dict[str, Any]
    goal: dict[str, Any]
    seed: int

    def task_dict(self, sampler: str, budget_s: float, backend: str = "pybullet",
                  sampler_settings: dict[str, Any] | None = None) -> dict[str, Any]:
        """The task of this problem, planned with ``sampler`` (and its ``sampler_settings``)."""
        samplers: dict[str, Any] = {"default": sampler}
        if sampler_settings:
            samplers["settings"] = {sampler: dict(sampler_settings)}
        return {
            "name": f"{self.skeleton}-{self.seed}",
            "backend": backend,
            "surfaces": [{"name": "table", "kind": "table"}],
            "object": {"shape": {"type": "cuboid", "size": self.size}, "start": self.start},
            "goal": {"stable": self.goal},
            "skeleton": SKELETONS[self.skeleton],
            "samplers": samplers,
            "planner": {"timeout_s": budget_s, "seed": self.seed},
            "perception": {"width": 320, "height": 240},
        }


def _in(region, rng):
    (x0, x1), (y0, y1) = region
    return [float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))]


def random_problem(skeleton: str, seed: int) -> Problem:
    """A reproducible random problem for ``skeleton`` (one of :data:`SKELETONS`)."""
    if skeleton not in SKELETONS:
        raise ValueError(f"unknown skeleton {skeleton!r}; choose from {', '.join(SKELETONS)}")
    rng = np.random.default_rng(seed)
    size = [round(float(s), 4) for s in rng.uniform(*SIZE_RANGE, 3)]
    face0 = int(rng.integers(6))
    face1 = int(rng.choice([f for f in range(6) if f != face0]))
    start_region = REORIENT_REGION if skeleton.startswith("G") else PULL_REGION
    goal_region = REORIENT_REGION if skeleton.endswith("G") else PULL_REGION
    start = {"surface": "table", "xy": _in(start_region, rng), "yaw_deg": float(rng.uniform(-90, 90)),
             "rpy_deg": list(FACE_DOWN_RPY[face0])}
    goal = {"surface": "table", "xy": _in(goal_region, rng), "yaw_deg": float(rng.uniform(-90, 90)),
            "rpy_deg": list(FACE_DOWN_RPY[face1])}
    return Problem(skeleton, size, start, goal, seed)


#: First entropy word of the single-step benchmark's random streams. The training cuboids
#: of ``rpo datagen`` come from ``default_rng([7, object_id])``; every stream here starts
#: with this different word and has more words, so no evaluation draw repeats a training one.
SINGLE_STEP_STREAM = 1919


def novel_cuboid(seed: int, index: int) -> list[float]:
    """Side lengths (m) of evaluation cuboid ``index`` of benchmark ``seed``: uniform in
    :data:`SIZE_RANGE`, from a stream distinct from the training objects' (see
    :data:`SINGLE_STEP_STREAM`); the same for any number of objects asked for."""
    rng = np.random.default_rng([SINGLE_STEP_STREAM, int(seed), int(index)])
    return [round(float(s), 4) for s in rng.uniform(*SIZE_RANGE, 3)]
