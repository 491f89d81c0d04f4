"""Joint-space planning with OMPL (RRTConnect + path simplification), backend-agnostic.

The planner knows nothing about a simulator: it is handed a state-validity function over
joint vectors. OMPL 2.x's nanobind bindings differ from the old Boost.Python ones (no
``ScopedState``; states are allocated from the space and indexed ``s[j]``); see the
platform notes. OMPL draws every random number from generators seeded from one global
seed generator, so re-seeding it before each query (:func:`plan_joint_path` does) makes a
query deterministic, as long as RRTConnect finishes within its time limit and the path
simplification is bounded by steps rather than time (it is).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

#: Longest joint-space segment (radians, Euclidean) between two collision checks inside
#: OMPL's motion validator. Callers verifying a path at 0.05 rad per joint (infinity norm)
#: check a subset of the configurations that OMPL has checked at this resolution or finer.
DEFAULT_RESOLUTION = 0.025


def _ompl():
    from ompl import base as ob, geometric as og, util as ou

    return ob, og, ou


def _seed_ompl(ou, seed: int) -> None:
    # OMPL reports an error (but still re-seeds) once generators exist: silence it, then
    # leave OMPL at warning level (its default prints every query).
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(int(seed) % 2_147_483_646 + 1)  # 0 is refused by OMPL
    ou.setLogLevel(ou.LogLevel.LOG_WARN)


def plan_joint_path(
    is_valid: Callable[[np.ndarray], bool],
    q_start: np.ndarray,
    q_goal: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    timeout: float = 2.0,
    seed: int = 0,
    simplify: bool = True,
    resolution: float = DEFAULT_RESOLUTION,
) -> np.ndarray | None:
    """A collision-free path from ``q_start`` to ``q_goal`` in a box of joint space.

    Args:
        is_valid: ``is_valid(q) -> bool`` for a ``(D,)`` joint vector.
        q_start, q_goal: ``(D,)`` endpoints; both must be valid and within the bounds.
        lower, upper: ``(D,)`` joint limits.
        timeout: seconds for RRTConnect (simplification comes on top; it is bounded by a
            number of steps, typically tens of milliseconds).
        seed: seeds OMPL's generators so the same query gives the same path.
        simplify: shorten the solution with OMPL's path simplifier (rope shortcutting,
            vertex reduction, collapsing close vertices). ``SimpleSetup.simplifySolution``
            is not used: with a time limit its result depends on the machine's load, and
            without one (``simplifyMax``) it is slower and gives longer paths here.
        resolution: joint-space distance (radians) between checks along each motion.

    Returns:
        ``(T, D)`` waypoints from ``q_start`` to ``q_goal`` (exactly those end values), or
        ``None`` when an endpoint is invalid or no exact solution is found in time.
    """
    ob, og, ou = _ompl()
    q_start = np.asarray(q_start, float)
    q_goal = np.asarray(q_goal, float)
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    d = len(q_start)
    if not (np.all(q_start >= lower - 1e-9) and np.all(q_start <= upper + 1e-9)
            and np.all(q_goal >= lower - 1e-9) and np.all(q_goal <= upper + 1e-9)):
        return None
    if not (is_valid(q_start) and is_valid(q_goal)):
        return None

    _seed_ompl(ou, seed)
    space = ob.RealVectorStateSpace(d)
    bounds = ob.RealVectorBounds(d)
    for j in range(d):
        bounds.setLow(j, float(lower[j]))
        bounds.setHigh(j, float(upper[j]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: bool(is_valid(np.fromiter((s[j] for j in range(d)), float, d))))
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(min(0.5, resolution / space.getMaximumExtent()))
    start, goal = space.allocState(), space.allocState()
    for j in range(d):
        start[j] = float(np.clip(q_start[j], lower[j], upper[j]))
        goal[j] = float(np.clip(q_goal[j], lower[j], upper[j]))
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(si))
    ss.setup()
    ss.solve(float(timeout))
    if not ss.haveExactSolutionPath():
        return None
    solution = ss.getSolutionPath()
    if simplify:
        # Step-bounded shortcutting (deterministic for a seed), not the time-bounded
        # simplifySolution(t), whose result depends on the machine's load.
        simplifier = ss.getPathSimplifier()
        simplifier.ropeShortcutPath(solution)
        simplifier.reduceVertices(solution)
        simplifier.collapseCloseVertices(solution)
        simplifier.ropeShortcutPath(solution)
    states = solution.getStates()
    path = np.array([[s[j] for j in range(d)] for s in states], float)
    path[0], path[-1] = q_start, q_goal
    return path


def interpolate_path(path: np.ndarray, max_step: float) -> np.ndarray:
    """Densify a joint path so no joint moves more than ``max_step`` between rows.

    ``path`` is ``(T, D)``; every original waypoint is kept, segments are split linearly
    into ``ceil(max |dq| / max_step)`` pieces. Returns ``(T', D)``, ``T' >= T``.
    """
    path = np.atleast_2d(np.asarray(path, float))
    if max_step <= 0:
        raise ValueError("max_step must be positive")
    if len(path) < 2:
        return path.copy()
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / max_step - 1e-12)))
        t = np.arange(1, n + 1, dtype=float)[:, None] / n
        out.append(a + t * (b - a))
    return np.concatenate(out)
