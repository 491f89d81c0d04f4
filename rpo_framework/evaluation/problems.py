"""Random planning problems on novel objects, as in the paper's multi-step protocol.

Cuboid sides are drawn uniformly from ``SIZE_RANGE`` (metres). A problem is a start stable
pose (a random face down, a random yaw, a position in the start region of the skeleton)
and a goal stable pose (for skeletons with grasp-reorient, a different face down) in the
goal region; both lie in the front half of the table, where both arms reach.

Cylinders and bottles (the task schema's ``cylinder`` and ``bottle`` shapes) generalise
the protocol beyond the training cuboids (:func:`random_problem` with ``shape``):

* a **cylinder** has two kinds of stable pose, *standing* on an end cap and *lying* on its
  side. Its grasp-reorient stands it up or lays it down. A lying cylinder rolls under a
  pulling palm (the pull's sticking-contact model does not hold), so pulls are only asked
  of a standing one: P->G starts standing and ends lying, G->P starts lying and ends
  standing, and P->G->P (which would pull a lying cylinder at one end) is skipped
  (:data:`SKIPPED`).
* a **bottle** has one stable pose, upright (lying, it rolls, and its neck keeps it off a
  level rest): its skeletons are pulls and bimanual **pick-place** moves, upright to
  upright (the ``G`` of a skeleton is ``pick_place``, whose start must lie in the region
  both arms reach, as a grasp-reorient's). All three skeletons are run.

Every draw of a problem comes from its ``seed`` alone (cuboids: the stream of the
original benchmark, so old seeds give the same problems; other shapes their own
streams).
"""

from __future__ import annotations

from dataclasses import dataclass, field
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


#: Object shapes of the multi-step benchmark (types of the task schema's ``object.shape``).
SHAPES = ("cuboid", "cylinder", "bottle")

#: Parameter ranges of the random objects, per shape: metres, except the bottle's neck,
#: given as fractions of its radius and height. Each parameter is drawn uniformly.
SHAPE_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "cuboid": {"side": SIZE_RANGE},
    "cylinder": {"radius": (0.025, 0.04), "height": (0.05, 0.09)},
    "bottle": {"radius": (0.025, 0.035), "height": (0.10, 0.16), "neck_radius_ratio": (0.35, 0.5),
               "neck_height_ratio": (0.2, 0.3)},
}

#: (shape, skeleton) pairs that are not run, and why.
SKIPPED: dict[tuple[str, str], str] = {
    ("cylinder", "PGP"): "one of its pulls would be of a lying cylinder, which rolls under the palm",
}

#: Stable poses of the round shapes (``rpy_deg`` of a stable pose spec).
STANDING, LYING = [0.0, 0.0, 0.0], [90.0, 0.0, 0.0]

#: First entropy word of each shape's problem stream (cuboids use ``default_rng(seed)``).
_SHAPE_STREAM = {"cylinder": 2001, "bottle": 2002}


def skeleton_skills(skeleton: str, shape: str = "cuboid") -> list[str]:
    """The skills of ``skeleton`` (``P``: pull_right, ``G``: grasp_reorient, for a bottle
    pick_place) for objects of ``shape``."""
    check_shape(shape)
    if skeleton not in SKELETONS:
        raise ValueError(f"unknown skeleton {skeleton!r}; choose from {', '.join(SKELETONS)}")
    if shape == "bottle":
        return ["pick_place" if s == "grasp_reorient" else s for s in SKELETONS[skeleton]]
    return list(SKELETONS[skeleton])


def check_shape(shape: str) -> str:
    if shape not in SHAPES:
        raise ValueError(f"unknown shape {shape!r}; choose from {', '.join(SHAPES)}")
    return shape


def shape_ranges(shape: str, overrides: dict[str, Any] | None = None) -> dict[str, tuple[float, float]]:
    """The parameter ranges of ``shape``: :data:`SHAPE_RANGES` with ``overrides``
    (parameter -> (low, high)) applied; unknown parameters and empty or inverted ranges
    raise ``ValueError``."""
    check_shape(shape)
    out = dict(SHAPE_RANGES[shape])
    for key, value in (overrides or {}).items():
        if key not in out:
            raise ValueError(f"{shape} has no parameter {key!r}; its parameters: {', '.join(out)}")
        try:
            lo, hi = (float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"{shape}.{key}: expected two numbers LOW:HIGH, got {value!r}") from None
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"{shape}.{key}: expected 0 < LOW <= HIGH, got {lo:g}:{hi:g}")
        if key.endswith("_ratio") and hi >= 1:
            raise ValueError(f"{shape}.{key}: a ratio must be below 1, got {hi:g}")
        out[key] = (lo, hi)
    return out


@dataclass
class Problem:
    skeleton: str
    size: list[float]
    start: dict[str, Any]
    goal: dict[str, Any]
    seed: int
    #: The task schema's ``object.shape`` (None: the cuboid of ``size``).
    shape: dict[str, Any] | None = None
    #: Skill names of the skeleton (None: :data:`SKELETONS`'s).
    skills: list[str] | None = None
    #: Preconditions of the task (skill -> list of {name, settings}), beyond the skills' defaults.
    preconditions: dict[str, Any] = field(default_factory=dict)

    @property
    def shape_type(self) -> str:
        return (self.shape or {}).get("type", "cuboid")

    def task_dict(self, sampler: str, budget_s: float, backend: str = "pybullet",
                  sampler_settings: dict[str, Any] | None = None, noise: bool | dict[str, Any] = False) -> dict[str, Any]:
        """The task of this problem, planned with ``sampler`` (and its ``sampler_settings``);
        ``noise`` turns on the perception's depth-noise model (``True``: its default
        parameters; a dict: those parameters, see ``perception.noise`` in the task schema)."""
        samplers: dict[str, Any] = {"default": sampler}
        if sampler_settings:
            samplers["settings"] = {sampler: dict(sampler_settings)}
        perception: dict[str, Any] = {"width": 320, "height": 240}
        if noise:
            perception["noise"] = {**(noise if isinstance(noise, dict) else {}), "enabled": True}
        task = {
            "name": f"{self.skeleton}-{self.seed}" if self.shape_type == "cuboid" else f"{self.shape_type}-{self.skeleton}-{self.seed}",
            "backend": backend,
            "surfaces": [{"name": "table", "kind": "table"}],
            "object": {"shape": dict(self.shape or {"type": "cuboid", "size": self.size}), "start": self.start},
            "goal": {"stable": self.goal},
            "skeleton": list(self.skills or SKELETONS[self.skeleton]),
            "samplers": samplers,
            "planner": {"timeout_s": budget_s, "seed": self.seed},
            "perception": perception,
        }
        if self.preconditions:
            task["preconditions"] = dict(self.preconditions)
        return task


def _in(region, rng):
    (x0, x1), (y0, y1) = region
    return [float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))]


def random_problem(skeleton: str, seed: int, shape: str = "cuboid",
                   ranges: dict[str, Any] | None = None) -> Problem:
    """A reproducible random problem for ``skeleton`` (one of :data:`SKELETONS`) on a
    random object of ``shape`` (one of :data:`SHAPES`, parameters drawn from
    :func:`shape_ranges` with ``ranges`` overriding). Raises ``ValueError`` for an unknown
    skeleton or shape and for a pair in :data:`SKIPPED`."""
    if skeleton not in SKELETONS:
        raise ValueError(f"unknown skeleton {skeleton!r}; choose from {', '.join(SKELETONS)}")
    rg = shape_ranges(shape, ranges)
    if (shape, skeleton) in SKIPPED:
        raise ValueError(f"{shape} {skeleton} is not a benchmark problem: {SKIPPED[shape, skeleton]}")
    start_region = REORIENT_REGION if skeleton.startswith("G") else PULL_REGION
    goal_region = REORIENT_REGION if skeleton.endswith("G") else PULL_REGION
    if shape == "cuboid":  # the original benchmark's stream, draw for draw
        rng = np.random.default_rng(seed)
        size = [round(float(s), 4) for s in rng.uniform(*rg["side"], 3)]
        face0 = int(rng.integers(6))
        face1 = int(rng.choice([f for f in range(6) if f != face0]))
        rpy0, rpy1 = list(FACE_DOWN_RPY[face0]), list(FACE_DOWN_RPY[face1])
        spec = None
    else:
        rng = np.random.default_rng([_SHAPE_STREAM[shape], int(seed)])
        draw = {k: round(float(rng.uniform(lo, hi)), 4) for k, (lo, hi) in rg.items()}
        if shape == "cylinder":
            spec = {"type": "cylinder", "radius": draw["radius"], "height": draw["height"]}
            size = [2 * draw["radius"], 2 * draw["radius"], draw["height"]]
            # pulls only of a standing cylinder: P->G stands then lies, G->P lies then stands
            rpy0, rpy1 = (list(STANDING), list(LYING)) if skeleton.startswith("P") else (list(LYING), list(STANDING))
        else:
            r, h = draw["radius"], draw["height"]
            spec = {"type": "bottle", "radius": r, "height": h, "neck_radius": round(r * draw["neck_radius_ratio"], 4),
                    "neck_height": round(h * draw["neck_height_ratio"], 4)}
            size = [2 * r, 2 * r, h]
            rpy0, rpy1 = list(STANDING), list(STANDING)
    start = {"surface": "table", "xy": _in(start_region, rng), "yaw_deg": float(rng.uniform(-90, 90)), "rpy_deg": rpy0}
    goal = {"surface": "table", "xy": _in(goal_region, rng), "yaw_deg": float(rng.uniform(-90, 90)), "rpy_deg": rpy1}
    skills = skeleton_skills(skeleton, shape)
    pre = {"pick_place": [{"name": "reorient_region"}]} if "pick_place" in skills else {}
    return Problem(skeleton, size, start, goal, seed, shape=spec, skills=skills, preconditions=pre)


def is_flip(problem: Problem) -> bool:
    """Whether the goal puts down the face opposite the one the object starts on (a 180
    degree turn, which one grasp-reorient cannot do with this palm on small boxes: see
    ``benchmarks/feasibility_map.py``)."""
    from ..geometry import rpy_to_matrix

    down = [rpy_to_matrix(np.radians(p["rpy_deg"])).T @ np.array([0.0, 0.0, -1.0])
            for p in (problem.start, problem.goal)]
    return bool(down[0] @ down[1] < -0.9)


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
