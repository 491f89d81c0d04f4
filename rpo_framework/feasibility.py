"""FeasibleMotion: the generic two-stage feasibility check of a skill's motion.

A skill describes its motion in Cartesian space as a
:class:`~rpo_framework.motion.CartesianMotion`: a list of
:class:`~rpo_framework.motion.MotionSegment` (approach, press, manipulate, release, ...), each a sparse sequence
of palm tip poses per active arm, the object's world pose along it (when it moves) and the
robot-object contacts it allows. :func:`check_motion` turns it into joint space and checks
it the way MoveIt's ``compute_cartesian_path`` does in the paper (appendix, "Feasibility
Checks"):

Stage 1 (cheap): inverse kinematics at the *start* configuration (palms at first contact)
and at the *final* configuration (palms at the end of the manipulation, object at its
subgoal), then robot collisions there: arms and palms against the surfaces, the robot
body, each other and the object, except the intended palm-object contacts. Failures are
:attr:`~rpo_framework.interfaces.FailureMode.COLLIDING_START` and
:attr:`~rpo_framework.interfaces.FailureMode.COLLIDING_GOAL`; a contact or final pose
without any IK solution is :attr:`~rpo_framework.interfaces.FailureMode.INFEASIBLE_PATH`
(at stage 1). The IK here is global and collision-aware: the robot's own (local) IK from
the home configuration first, then, when that fails or collides, distinct solutions of a
batched damped-least-squares IK seeded from the library of an
:class:`~rpo_framework.kinematics.ArmModel` identified from ``robot.fk`` (polished and
verified by the robot's IK; :func:`rpo_framework.kinematics.ik_candidates`), preferring
solutions away from joint limits; for two arms, combinations in order of rank.

Stage 2 (only when stage 1 passes): IK along the whole Cartesian path, each waypoint seeded
from the previous one (the robot's local IK, like MoveIt's cartesian path), rejecting joint
jumps larger than ``max_joint_jump`` between consecutive waypoints (a branch switch),
joint limits, a minimum Yoshikawa manipulability ``sqrt(det(J J^T))`` against
singularities (the identified arm model's Jacobians, in one batch per segment; for an arm
that cannot be identified, ``robot.jacobian(arm, q)`` or finite differences of FK), robot collisions along the path (with the object
moved along its path while it is carried) and, for segments that carry the object through
the air, the object's own clearance from the support surfaces. When tracking a segment
fails, it is retried with seeds interpolated towards IK solutions at the segment's far
end, and the whole path from the next start configuration (``start_attempts``). When the
path fails from all of them, the first ``layer_starts`` are tried again with a layered
search through each waypoint's IK solutions (:func:`_track_layers`): one start
configuration's tracked branch can run into a joint limit in the middle of a carry although
every waypoint is reachable (on the skills benchmark's stream this was most of the
grasp-reorient rejections). Any failure is
:attr:`~rpo_framework.interfaces.FailureMode.INFEASIBLE_PATH`; its reason is the first
tracking failure.

The check leaves the world exactly as it found it: collision queries see the object where
the motion puts it through the robot's ``object_at(T)`` override when it has one (the
shipped backends answer queries in a separate kinematic world), otherwise the object is
teleported inside a ``snapshot()``/``restore()`` pair; the robot queries (``ik``, ``fk``,
``in_collision``) do not change the simulated state. The joint-space result is stored on
the segments (``segment.q``) and returned as ``Feasibility.motion`` so that execution
reuses it; waypoints are sparse (the skills use 2 cm / 10 degrees) and execution
densifies them.
"""

from __future__ import annotations

import itertools
from typing import Any, Iterator, Sequence

import numpy as np

from .geometry import invert, slerp_rotations, transform_points
from .interfaces import Backend, FailureMode, Feasibility, Robot
from .kinematics import ik_candidates, local_ik, manipulability_batch
from .motion import CartesianMotion, FeasibilitySettings, MotionSegment, Pair


class _FreeConfigurations:
    """Collision-free configurations of several arms at given tip poses, best first.

    Each arm's IK candidates (nearest to the seed first, computed only as far as needed)
    are screened alone (the other arms at ``base``); combinations are tried in order of
    rank sum and checked together. ``reason`` and ``out_of_reach`` tell why there is none:
    an arm without any IK solution, or collisions.
    """

    def __init__(self, robot: Robot, arms: Sequence[str], poses: dict[str, np.ndarray], seed: np.ndarray,
                 base: np.ndarray, allow: Sequence[Pair], max_candidates: int = 8, max_rank: int = 3):
        self.robot, self.arms, self.poses, self.allow = robot, list(arms), poses, allow
        self.seed, self.base = np.asarray(seed, float), np.asarray(base, float)
        self.max_rank = max_rank
        self.reason: str = ""
        self.out_of_reach = False
        self._gens = {a: ik_candidates(robot, a, poses[a], self.seed[robot.arm_slice(a)], max_candidates)
                      for a in self.arms}
        self._free: dict[str, list[np.ndarray]] = {a: [] for a in self.arms}
        self._done = {a: False for a in self.arms}
        self._seen_any = {a: False for a in self.arms}

    def _candidate(self, arm: str, i: int) -> np.ndarray | None:
        """The ``i``-th collision-free (alone) IK candidate of ``arm``, or ``None``."""
        free = self._free[arm]
        sl = self.robot.arm_slice(arm)
        while len(free) <= i and not self._done[arm]:
            cand = next(self._gens[arm], None)
            if cand is None:
                self._done[arm] = True
                if not self._seen_any[arm]:
                    self.out_of_reach = True
                    self.reason = f"{arm} pose is out of reach (no IK)"
                break
            self._seen_any[arm] = True
            q = self.base.copy()
            q[sl] = cand
            rep = self.robot.in_collision(q, allow=self.allow)
            if not rep:
                free.append(cand)
            elif not self.reason:
                self.reason = f"collides: {_pairs(rep)}"
        return free[i] if i < len(free) else None

    def __iter__(self) -> Iterator[np.ndarray]:
        n = len(self.arms)
        for total in range(n * self.max_rank):
            for ix in itertools.product(range(self.max_rank), repeat=n):
                if sum(ix) != total:
                    continue
                cands = [self._candidate(a, i) for a, i in zip(self.arms, ix)]
                if any(c is None for c in cands):
                    if any(self._free[a] == [] and self._done[a] for a in self.arms):
                        return  # an arm has no collision-free solution at all
                    continue
                q = self.base.copy()
                for a, c in zip(self.arms, cands):
                    q[self.robot.arm_slice(a)] = c
                if n > 1:
                    rep = self.robot.in_collision(q, allow=self.allow)
                    if rep:
                        self.reason = self.reason or f"collides: {_pairs(rep)}"
                        continue
                yield q


def _surface_boxes(backend: Backend) -> list[tuple[np.ndarray, np.ndarray]]:
    """(inverse top-frame pose, half extents incl. thickness below the top) per surface."""
    out = []
    try:
        surfaces = backend.surfaces()
    except Exception:  # a backend without surface descriptions: no clearance check
        return out
    for s in surfaces.values():
        top = getattr(s, "top_frame", None)
        size = getattr(s, "size", None)
        if top is None or size is None:
            continue
        out.append((invert(s.top_frame()), np.asarray(size, float)))
    return out


def object_clear_of_surfaces(points: np.ndarray, poses: np.ndarray, start_pose: np.ndarray,
                             boxes: Sequence[tuple[np.ndarray, np.ndarray]], clearance: float) -> int | None:
    """Index of the first object pose at which the object's ``points`` (taken at
    ``start_pose``) come within ``clearance`` of a surface box, or ``None``."""
    if not boxes or len(points) == 0:
        return None
    T_inv0 = invert(start_pose)
    local = transform_points(T_inv0, points)  # points in the object frame
    for k, P in enumerate(poses):
        world = transform_points(P, local)
        for T_inv, size in boxes:
            q = transform_points(T_inv, world)
            inside = ((np.abs(q[:, 0]) <= size[0] / 2 + clearance) & (np.abs(q[:, 1]) <= size[1] / 2 + clearance)
                      & (q[:, 2] <= clearance) & (q[:, 2] >= -size[2] - clearance))
            if inside.any():
                return k
    return None


class _World:
    """Places the object for collision queries and puts everything back on exit.

    A robot whose ``object_at(T)`` gives a context manager (under which its collision
    queries see the object at ``T``, as the shipped backends' query worlds do) is used as
    is: the simulated world is never touched. Otherwise (``None``, the
    :meth:`Robot.object_at` default) the object is teleported with ``set_object_pose``
    inside a ``snapshot()``/``restore()`` pair.
    """

    def __init__(self, backend: Backend, robot: Robot):
        self.backend = backend
        self.robot = robot
        self._ctx = None
        self._snapshot = None
        self._current = None

    def __enter__(self) -> "_World":
        return self

    def place(self, T: np.ndarray) -> None:
        """Let the following collision queries see the object at world pose ``T``."""
        T = np.asarray(T, float)
        if self._current is not None and np.array_equal(T, self._current):
            return
        self._current = T.copy()
        ctx = self.robot.object_at(T)
        if ctx is not None:
            if self._ctx is not None:
                self._ctx.__exit__(None, None, None)
            self._ctx = ctx
            self._ctx.__enter__()
            return
        if self._snapshot is None:
            self._snapshot = self.backend.snapshot()
        self.backend.set_object_pose(T)

    def __exit__(self, *exc) -> None:
        if self._ctx is not None:
            self._ctx.__exit__(None, None, None)
            self._ctx = None
        if self._snapshot is not None:
            self.backend.restore(self._snapshot)
            self._snapshot = None


def _jump(qa: np.ndarray, qb: np.ndarray) -> float:
    return float(np.max(np.abs(qb - qa)))


# ------------------------------------------------------------------------------- the check


def check_motion(motion: CartesianMotion, backend: Backend,
                 settings: FeasibilitySettings = FeasibilitySettings()) -> Feasibility:
    """Run the two-stage FeasibleMotion on ``motion``; on success every segment's ``q`` is
    filled and the result's ``motion`` is ``motion``. The world is left as found."""
    robot = backend.robot
    with _World(backend, robot) as world:
        return _check(motion, robot, world, backend, settings)


def _limits(robot: Robot, margin: float) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = robot.joint_limits()
    return np.asarray(lo, float) + margin, np.asarray(hi, float) - margin


def _check(motion: CartesianMotion, robot: Robot, world: _World, backend: Backend,
           st: FeasibilitySettings) -> Feasibility:
    arms = motion.arms
    segs = motion.segments
    q_rest = np.asarray(motion.q_rest, float)

    # ------------------------------------------------------------------ stage 1
    start_seg = segs[motion.start_segment]
    g_seg, g_idx = motion.goal_index
    goal_seg = segs[g_seg]
    world.place(motion.object_pose)
    starts = _FreeConfigurations(robot, arms, {a: start_seg.palm[a][0] for a in arms}, q_rest, q_rest,
                                 start_seg.allow)
    start_iter = iter(starts)
    q_start = next(start_iter, None)
    if q_start is None:
        mode = FailureMode.INFEASIBLE_PATH if starts.out_of_reach else FailureMode.COLLIDING_START
        return Feasibility.failure(mode, f"start configuration: {starts.reason}", 1)

    goal_obj = goal_seg.object_poses[g_idx] if goal_seg.object_poses is not None else _object_pose_before(motion, g_seg)
    world.place(goal_obj)
    goals = _FreeConfigurations(robot, arms, {a: goal_seg.palm[a][g_idx] for a in arms}, q_start, q_rest,
                                goal_seg.allow)
    if next(iter(goals), None) is None:
        mode = FailureMode.INFEASIBLE_PATH if goals.out_of_reach else FailureMode.COLLIDING_GOAL
        return Feasibility.failure(mode, f"final configuration: {goals.reason}", 1)

    # ------------------------------------------------------------------ stage 2
    # The whole path from the best start configuration; when it fails, from the next ones.
    # Tracking first; then, from the first ``layer_starts`` of them, the layered search.
    failure = None
    tried = []
    for attempt in range(max(1, st.start_attempts)):
        if attempt > 0:
            q_start = next(start_iter, None)
            if q_start is None:
                break
        tried.append(q_start)
        result = _path(motion, robot, world, backend, st, q_start, layers=False)
        if result is None:
            return Feasibility.success(motion)
        failure = failure or result
    if st.layer_width > 0:
        for q_start in tried[: st.layer_starts]:
            if _path(motion, robot, world, backend, st, q_start, layers=True) is None:
                return Feasibility.success(motion)
    return failure


def _path(motion: CartesianMotion, robot: Robot, world: _World, backend: Backend, st: FeasibilitySettings,
          q_start: np.ndarray, layers: bool = False) -> Feasibility | None:
    """Stage 2 from ``q_start``; ``None`` when the path is feasible (``seg.q`` filled)."""
    arms = motion.arms
    segs = motion.segments
    lo, hi = _limits(robot, st.joint_limit_margin)
    solved: list[np.ndarray | None] = [None] * len(segs)
    order = [(i, +1) for i in range(motion.start_segment, len(segs))] + \
            [(i, -1) for i in range(motion.start_segment - 1, -1, -1)]
    for i, direction in order:
        seg = segs[i]
        prev = (q_start if i == motion.start_segment else solved[i - 1][-1]) if direction > 0 else solved[i + 1][0]
        Q = _track(robot, arms, seg, prev, direction, st, lo, hi)
        if isinstance(Q, str):
            # Tracking from the previous waypoint drifted into a limit or switched branch:
            # retry with seeds interpolated towards IK solutions at the segment's far end.
            far = seg.n_waypoints - 1 if direction > 0 else 0
            ends = _FreeConfigurations(robot, arms, {a: seg.palm[a][far] for a in arms}, prev, prev, seg.allow)
            for q_end in itertools.islice(iter(ends), st.segment_retries):
                Q2 = _track(robot, arms, seg, prev, direction, st, lo, hi, toward=q_end)
                if not isinstance(Q2, str):
                    Q = Q2
                    break
        if isinstance(Q, str) and layers:
            # Still none: search the IK solutions of every waypoint, layer by layer.
            Q2 = _track_layers(robot, arms, seg, prev, direction, st, lo, hi)
            if not isinstance(Q2, str):
                Q = Q2
        if isinstance(Q, str):
            return Feasibility.failure(FailureMode.INFEASIBLE_PATH, Q, 2)
        solved[i] = Q

    # manipulability against singularities
    for i, seg in enumerate(segs):
        Q = solved[i]
        W = len(Q)
        ks = np.array(sorted(set(range(0, W, max(1, st.manipulability_stride))) | {W - 1}))
        for arm in arms:
            m = manipulability_batch(robot, arm, Q[ks][:, robot.arm_slice(arm)], st.fd_step)
            if np.min(m) < st.min_manipulability:
                k = int(ks[int(np.argmin(m))])
                return Feasibility.failure(FailureMode.INFEASIBLE_PATH,
                                           f"{seg.label}: {arm} arm near a singularity at waypoint {k} "
                                           f"(manipulability {np.min(m):.2e})", 2)

    # collisions along the path
    boxes = None
    for i, seg in enumerate(segs):
        Q = solved[i]
        if seg.object_poses is None:
            world.place(_object_pose_before(motion, i))
            rep = robot.path_in_collision(Q, allow=seg.allow, max_step=st.collision_step)
            if rep:
                return Feasibility.failure(FailureMode.INFEASIBLE_PATH, f"{seg.label}: path collides: {_pairs(rep)}", 2)
        else:
            for k in range(len(Q)):
                world.place(seg.object_poses[k])
                rep = robot.in_collision(Q[k], allow=seg.allow)
                if rep:
                    return Feasibility.failure(FailureMode.INFEASIBLE_PATH,
                                               f"{seg.label}: collides at waypoint {k}: {_pairs(rep)}", 2)
        for k in seg.free_ends:
            world.place(seg.object_poses[k] if seg.object_poses is not None else _object_pose_before(motion, i))
            rep = robot.in_collision(Q[k], allow=())
            if rep:
                return Feasibility.failure(FailureMode.INFEASIBLE_PATH,
                                           f"{seg.label}: waypoint {k} must be free of contact: {_pairs(rep)}", 2)
        if seg.check_object_clearance and seg.object_poses is not None:
            if boxes is None:
                boxes = _surface_boxes(backend)
            k = object_clear_of_surfaces(motion.cloud_points, seg.object_poses, motion.object_pose, boxes,
                                         st.surface_clearance)
            if k is not None:
                return Feasibility.failure(FailureMode.INFEASIBLE_PATH,
                                           f"{seg.label}: the carried object hits a surface at waypoint {k}", 2)

    for seg, Q in zip(segs, solved):
        seg.q = Q
    return None


def _track(robot: Robot, arms: Sequence[str], seg: MotionSegment, prev: np.ndarray, direction: int,
           st: FeasibilitySettings, lo: np.ndarray, hi: np.ndarray,
           toward: np.ndarray | None = None) -> np.ndarray | str:
    """IK along one segment from the configuration ``prev`` at its near end (its first
    waypoint for ``direction > 0``, its last otherwise), each waypoint seeded from the one
    before, or, given ``toward`` (a configuration at the far end), from the joint-space
    interpolation between ``prev`` and ``toward``. Returns ``(W, 14)`` or a reason."""
    W = seg.n_waypoints
    many = len(arms) > 1  # the local IK of several arms in one call (``robot.ik_local``)
    Q = np.repeat(np.asarray(prev, float)[None], W, axis=0)
    idxs = list(range(1, W)) if direction > 0 else list(range(W - 2, -1, -1))
    q_prev = np.asarray(prev, float)
    for n, k in enumerate(idxs, start=1):
        if toward is not None:
            f = n / len(idxs)
            seed = (1 - f) * np.asarray(prev, float) + f * toward
        else:
            seed = q_prev
        q_k = q_prev.copy()
        if many:  # all arms in one batched solve
            sols = robot.ik_local({a: seg.palm[a][k] for a in arms}, {a: seed[robot.arm_slice(a)] for a in arms})
        for arm in arms:
            sl = robot.arm_slice(arm)
            q = sols[arm] if many else local_ik(robot, arm, seg.palm[arm][k], seed[sl])
            if q is None:
                return f"{seg.label}: {arm} waypoint {k}/{W - 1} has no IK solution"
            q_k[sl] = q
        if _jump(q_prev, q_k) > st.max_joint_jump:
            return f"{seg.label}: joint jump of {_jump(q_prev, q_k):.2f} rad at waypoint {k}"
        if np.any(q_k < lo) or np.any(q_k > hi):
            return f"{seg.label}: joint limit at waypoint {k}"
        Q[k] = q_k
        q_prev = q_k
    return Q


def _densifies(robot: Robot, arm: str, A: np.ndarray, B: np.ndarray, qa: np.ndarray, qb: np.ndarray,
               pieces: int = 4) -> bool:
    """Whether the step from ``qa`` (palm at ``A``) to ``qb`` (at ``B``) survives execution's
    densification: at ``pieces - 1`` poses between ``A`` and ``B`` (linear translation,
    slerp) the local IK, seeded from the previous one, lands within ``EXEC_JUMP`` of the
    joint-space interpolation (execution falls back to that interpolation, off the
    Cartesian path, where it does not)."""
    f = np.arange(1, pieces) / pieces
    rots = slerp_rotations(A[:3, :3], B[:3, :3], f)
    q_prev = qa
    for n, fn in enumerate(f):
        T = np.eye(4)
        T[:3, :3] = rots[n]
        T[:3, 3] = (1 - fn) * A[:3, 3] + fn * B[:3, 3]
        q_lin = (1 - fn) * qa + fn * qb
        sol = local_ik(robot, arm, T, q_prev)
        if sol is None or np.max(np.abs(sol - q_lin)) >= EXEC_JUMP:
            return False
        q_prev = sol
    return True


def _track_layers(robot: Robot, arms: Sequence[str], seg: MotionSegment, prev: np.ndarray, direction: int,
                  st: FeasibilitySettings, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | str:
    """One segment as a search through layers of IK solutions, one layer per waypoint.

    Tracking from one configuration follows one branch of the arm's self-motion, and a
    turn of the wrist can drive that branch into a joint limit although every waypoint is
    reachable. Here each arm's layer ``k`` holds the local IK answers seeded from the
    nodes of layer ``k - 1`` and a few global solutions (:func:`ik_candidates`), within the
    joint limits; a node joins when some node before it is within ``max_joint_jump`` and,
    for a jump over ``EXEC_JUMP / 2``, the step survives execution's densification
    (:func:`_densifies`).
    Each layer keeps the ``layer_width`` nodes whose largest jump so far is smallest; the
    path ends at the best node of the last layer. The arms are searched independently
    (collisions are checked on the result, as for :func:`_track`)."""
    W = seg.n_waypoints
    idxs = list(range(1, W)) if direction > 0 else list(range(W - 2, -1, -1))
    near = 0 if direction > 0 else W - 1
    Q = np.repeat(np.asarray(prev, float)[None], W, axis=0)
    for arm in arms:
        sl = robot.arm_slice(arm)
        lo_a, hi_a = lo[sl], hi[sl]
        nodes, cost = [np.asarray(prev, float)[sl]], [0.0]
        history: list[tuple[list[np.ndarray], list[int]]] = []
        k_prev = near
        for k in idxs:
            T = seg.palm[arm][k]
            cands = [local_ik(robot, arm, T, q) for q in nodes]
            cands += list(itertools.islice(ik_candidates(robot, arm, T, nodes[0], st.layer_global + 1),
                                           st.layer_global + 1))
            found: list[tuple[float, np.ndarray, int]] = []
            for c in cands:
                if c is None or np.any(c < lo_a) or np.any(c > hi_a):
                    continue
                if any(np.max(np.abs(c - f)) < 0.02 for _, f, _ in found):
                    continue
                for pi in np.argsort([_jump(q, c) for q in nodes], kind="stable"):
                    q = nodes[pi]
                    j = _jump(q, c)
                    if j > st.max_joint_jump:
                        break
                    if j > EXEC_JUMP / 2 and not _densifies(robot, arm, seg.palm[arm][k_prev], T, q, c):
                        continue
                    found.append((max(cost[pi], j), c, int(pi)))
                    break
            if not found:
                return f"{seg.label}: {arm} waypoint {k}/{W - 1}: no IK solution continues the path"
            found.sort(key=lambda t: t[0])
            found = found[: st.layer_width]
            history.append((nodes, [f[2] for f in found]))
            nodes, cost = [f[1] for f in found], [f[0] for f in found]
            k_prev = k
        # back from the best node of the last layer
        pick = 0
        path = [nodes[pick]]
        for layer_nodes, parents in reversed(history):
            pick = parents[pick]
            path.append(layer_nodes[pick])
        path = path[::-1]  # path[n] belongs to waypoint near, then idxs[n - 1]
        for n, k in enumerate([near] + idxs):
            Q[k, sl] = path[n]
    return Q


#: rad: how far from the joint interpolation execution's IK may land between checked
#: waypoints before it falls back to the interpolation (see ``skills_base._densify``);
#: :func:`_track_layers` checks the steps it takes against it.
EXEC_JUMP = 0.2


def _object_pose_before(motion: CartesianMotion, seg_index: int) -> np.ndarray:
    """World pose of the object during segment ``seg_index`` when that segment does not
    move it: where the last moving segment before it left it, else the start pose."""
    for j in range(seg_index - 1, -1, -1):
        if motion.segments[j].object_poses is not None:
            return motion.segments[j].object_poses[-1]
    return motion.object_pose


def _pairs(rep: Any) -> str:
    pairs = getattr(rep, "pairs", None) or []
    return ", ".join(f"{a}-{b}" for a, b in pairs[:4]) or "collision"


__all__ = [
    "EXEC_JUMP",
    "check_motion",
    "object_clear_of_surfaces",
]
