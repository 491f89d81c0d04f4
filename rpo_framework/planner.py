"""Algorithm 1 of the paper (appendix, "Sampling-based Planning Algorithm").

One buffer of search nodes per skeleton step; the root node (the observed cloud, identity
transform) starts in ``B_1``. Each pass over the skeleton draws at most ``K_max`` samples per
step: a node is popped uniformly at random from ``B_t``, its cloud is checked against the
step's preconditions, a sampler proposes ``(T_o, T_pc)`` conditioned on the cloud (on the
last step ``T_o`` is replaced by the analytic ``T_des · (∏ T_o)^-1``; when the object is
symmetric, ``T_des`` is whichever of the equivalent desired transforms asks the least
rotation of that step), the skill checks
FeasibleMotion in two stages, and a feasible child (the cloud moved by ``T_o``) joins
``B_{t+1}``; a child bound for ``B_T`` joins it only when the last skill refuses not every
desired transform from it (:meth:`~rpo_framework.interfaces.Skill.refuse_subgoal`: a pull
cannot tilt), and the last step aims only at those it does not refuse. A feasible last
step ends the search; the plan is read back along the parents. When a pass ends without a plan the search starts again at step 1, so new start clouds keep
entering the buffers, until the timeout.

Samplers are asked for batches: the ``K_max`` pops of one step are grouped by node and each
node's proposals come from one ``sample(..., n)`` call. The statistics count the samples as
Algorithm 1 draws them, one at a time: the pass that finds the plan counts the last step's
pops up to the feasible one, not the rest of its batch.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from .geometry import invert
from .interfaces import (Backend, CloudState, FailureMode, Feasibility, Precondition, SampleContext, Sampler,
                         Skill, SkillParams)


@dataclass
class PlanNode:
    """A node of the search: a cloud, the parameters that produced it and its parent."""

    cloud: CloudState
    params: SkillParams | None = None
    parent: "PlanNode | None" = None
    step: int = -1  # skeleton step that produced this node (-1: root)
    feasibility: Feasibility | None = None
    #: For a node of the last step's buffer: the last step's subgoals, one per desired
    #: transform that the last skill does not refuse from this node (K, 4, 4).
    final_subgoals: np.ndarray | None = None


@dataclass
class StepSpec:
    """What the planner composes for one skeleton step."""

    skill: Skill
    sampler: Sampler
    preconditions: Sequence[Precondition] = ()
    #: The surface the object rests on after the step; ``None``: the one it is on.
    target_surface: str | None = None

    def surface_after(self, cloud: CloudState) -> str:
        """Where the object rests after this step from ``cloud``: the step's target, else the
        surface the cloud rests on, else the table (a cloud whose surface is not known)."""
        return self.target_surface or cloud.surface or "table"


@dataclass
class PlanStep:
    skill: str
    params: SkillParams
    cloud_before: CloudState
    cloud_after: CloudState
    feasibility: Feasibility | None = None


@dataclass
class PlanStats:
    """What the search did: samples per step, checks per stage, failures by mode, times."""

    samples_per_step: list[int]
    checks_stage1: int = 0
    checks_stage2: int = 0
    failures: Counter = field(default_factory=Counter)
    passes: int = 0
    sampling_time_s: float = 0.0
    checking_time_s: float = 0.0
    planning_time_s: float = 0.0
    buffer_sizes: list[int] = field(default_factory=list)
    timed_out: bool = False
    #: Feasible children of the last step but one that were not kept: the last skill
    #: refuses every goal pose from them (``Skill.refuse_subgoal``).
    dead_ends: int = 0
    #: Proposals the samplers returned (more than the samples where ``dead_end_oversample``
    #: asks for more than it keeps).
    proposals: int = 0

    @property
    def samples(self) -> int:
        return int(sum(self.samples_per_step))

    def as_dict(self) -> dict[str, Any]:
        return {
            "samples": self.samples,
            "samples_per_step": list(self.samples_per_step),
            "checks": {"stage1": self.checks_stage1, "stage2": self.checks_stage2},
            "failures": {m.value: int(self.failures.get(m, 0)) for m in FailureMode},
            "passes": self.passes,
            "sampling_time_s": round(self.sampling_time_s, 4),
            "checking_time_s": round(self.checking_time_s, 4),
            "planning_time_s": round(self.planning_time_s, 4),
            "buffer_sizes": list(self.buffer_sizes),
            "timed_out": self.timed_out,
            "dead_ends": self.dead_ends,
            "proposals": self.proposals,
        }


@dataclass
class Plan:
    found: bool
    steps: list[PlanStep]
    stats: PlanStats
    reason: str = ""

    def total_transform(self) -> np.ndarray:
        """∏ T_o over the steps (applied first to last)."""
        T = np.eye(4)
        for s in self.steps:
            T = s.params.T_o @ T
        return T


ProgressFn = Callable[[dict[str, Any]], None]


def plan(
    root: CloudState,
    T_des: np.ndarray,
    steps: Sequence[StepSpec],
    backend: Backend | None,
    *,
    k_max: int = 10,
    timeout_s: float = 300.0,
    dead_end_oversample: int = 1,
    rng: np.random.Generator | None = None,
    surfaces: dict[str, Any] | None = None,
    surface_points: dict[str, np.ndarray] | None = None,
    progress: ProgressFn | None = None,
    clock: Callable[[], float] = time.perf_counter,
    goal_alternatives: Sequence[np.ndarray] = (),
) -> Plan:
    """Search for feasible ``(T_o, T_pc)`` for every step of the skeleton (Algorithm 1).

    Args:
        root: the observed object cloud (``T_from_root`` = identity).
        T_des: desired world-frame object transform; a found plan's subgoals compose to it.
        steps: one :class:`StepSpec` per skeleton step.
        backend: handed to skills for FeasibleMotion (and to privileged samplers).
        k_max: maximum samples per step per pass.
        dead_end_oversample: on the last step but one, ask the sampler for up to this many
            times the proposals a node needs, in growing batches, until enough are in hand
            from whose child the last skill can reach a goal pose; those come first. 1 (the
            paper's algorithm): the proposals as they come. Tasks default to 32
            (``planner.dead_end_oversample``).
        timeout_s: wall-clock budget; the search returns a failure when it is spent.
        rng: the only source of randomness (buffer pops; handed to samplers).
        progress: called after every step of every pass with a dict of counters.
        goal_alternatives: desired transforms equivalent to ``T_des`` (the object's
            symmetries, :meth:`rpo_framework.task.Task.goal_poses`); the last step aims at
            the one nearest in rotation to each node's cloud.

    Returns:
        A :class:`Plan`; ``found`` is False on timeout, with the statistics so far, and at
        once (with the reason) when the start fails a precondition of the first step or,
        for a one-step skeleton, its skill refuses every goal pose.
    """
    if not steps:
        raise ValueError("the plan skeleton is empty")
    rng = rng if rng is not None else np.random.default_rng(0)
    T_des = np.asarray(T_des, float)
    goals = np.stack([T_des, *[np.asarray(T, float) for T in goal_alternatives]])
    n_steps = len(steps)
    stats = PlanStats(samples_per_step=[0] * n_steps)
    buffers: list[list[PlanNode]] = [[] for _ in range(n_steps)]
    t0 = clock()

    def expired() -> bool:
        return clock() - t0 > timeout_s

    def finish(found: bool, final: PlanNode | None, reason: str) -> Plan:
        stats.planning_time_s = clock() - t0
        stats.buffer_sizes = [len(b) for b in buffers]
        stats.timed_out = not found and reason == "timeout"
        return Plan(found=found, steps=_backtrack(final, steps) if final else [], stats=stats, reason=reason)

    last_skill = steps[-1].skill
    start = PlanNode(cloud=root)
    # the start is the only node the first step ever pops: one that fails a precondition
    # of it (a function of the cloud alone) fails every pass until the budget is spent
    why = _failed_precondition(steps[0].preconditions, root,
                               SampleContext(step=0, last=n_steps == 1, rng=rng, surfaces=surfaces or {},
                                             surface_points=surface_points or {},
                                             target_surface=steps[0].surface_after(root), backend=backend))
    if why is not None:
        stats.failures[FailureMode.PRECONDITION] += 1
        return finish(False, None, f"the start fails a precondition of {steps[0].skill.name}: {why}")
    if n_steps == 1:
        start.final_subgoals, why = _reachable_subgoals(goals, root, last_skill)
        if not len(start.final_subgoals):
            return finish(False, None, f"{last_skill.name} cannot reach the goal from the start: {why}")
    buffers[0].append(start)

    while True:
        stats.passes += 1
        for t, spec in enumerate(steps):
            last = t == n_steps - 1
            if expired():
                return finish(False, None, "timeout")
            if not buffers[t]:
                continue
            # Pop K_max nodes and check their preconditions.
            picks = rng.integers(len(buffers[t]), size=k_max)
            popped = [buffers[t][i] for i in picks]
            ctx_for: dict[int, SampleContext] = {}
            wanted: dict[int, int] = {}
            order: list[tuple[int, PlanNode]] = []  # (pop index, node) of the pops that pass
            refused: list[int] = []  # pop indices whose node fails a precondition
            for k, node in enumerate(popped):
                ctx = ctx_for.get(id(node))
                if ctx is None:
                    ctx = SampleContext(step=t, last=last, rng=rng, surfaces=surfaces or {},
                                        surface_points=surface_points or {},
                                        target_surface=spec.surface_after(node.cloud),
                                        fixed_subgoal=_final_subgoal(node.final_subgoals, rng) if last else None,
                                        backend=backend)
                    ctx_for[id(node)] = ctx
                reason = _failed_precondition(spec.preconditions, node.cloud, ctx)
                stats.samples_per_step[t] += 1
                if reason is not None:
                    stats.failures[FailureMode.PRECONDITION] += 1
                    refused.append(k)
                    continue
                wanted[id(node)] = wanted.get(id(node), 0) + 1
                order.append((k, node))
            # One batched sampler call per distinct node.
            proposals: dict[int, list[SkillParams]] = {}
            ahead = t == n_steps - 2 and dead_end_oversample > 1
            for node in {id(n): n for _, n in order}.values():
                ctx, n_want = ctx_for[id(node)], wanted[id(node)]
                ts = clock()
                if ahead:
                    got = _finishable_proposals(spec, node.cloud, ctx, n_want, dead_end_oversample, goals, last_skill,
                                                stats)
                else:
                    got = list(spec.sampler.sample(node.cloud, spec.skill, ctx, n_want))
                    stats.proposals += len(got)
                stats.sampling_time_s += clock() - ts
                proposals[id(node)] = got[:n_want]
            for k, node in order:
                if expired():
                    return finish(False, None, "timeout")
                queue = proposals[id(node)]
                if not queue:
                    stats.failures[FailureMode.NO_SAMPLE] += 1
                    continue
                params = queue.pop(0)
                if last:
                    params = params.with_subgoal(ctx_for[id(node)].fixed_subgoal)
                ts = clock()
                feas = spec.skill.feasible(params, node.cloud, backend)
                stats.checking_time_s += clock() - ts
                stats.checks_stage1 += 1
                stats.checks_stage2 += int(feas.stage >= 2)
                if not feas.ok:
                    stats.failures[feas.mode or FailureMode.INFEASIBLE_PATH] += 1
                    continue
                child = PlanNode(cloud=node.cloud.transformed(params.T_o, surface=ctx_for[id(node)].target_surface),
                                 params=params, parent=node, step=t, feasibility=feas)
                if last:
                    # Algorithm 1 draws one sample at a time and stops at the first feasible
                    # last step: the pops after this one were batched but never drawn
                    stats.samples_per_step[t] -= k_max - (k + 1)
                    stats.failures[FailureMode.PRECONDITION] -= sum(i > k for i in refused)
                    return finish(True, child, "")
                if t + 1 == n_steps - 1:
                    child.final_subgoals, _ = _reachable_subgoals(goals, child.cloud, last_skill)
                    if not len(child.final_subgoals):
                        stats.dead_ends += 1
                        continue
                buffers[t + 1].append(child)
            if progress is not None:
                progress({"pass": stats.passes, "step": t, "samples": stats.samples,
                          "buffers": [len(b) for b in buffers], "elapsed_s": clock() - t0,
                          "failures": {m.value: c for m, c in stats.failures.items()}})


#: Goal alternatives whose rotation from a node is within this of the smallest are ties.
GOAL_TIE_DEG = 1.0


def _reachable_subgoals(goals: np.ndarray, cloud: CloudState, skill: Skill) -> tuple[np.ndarray, str]:
    """The last step's subgoals ``T_des · T_from_root^-1`` from ``cloud`` for the desired
    transforms ``goals`` (K, 4, 4, the goal's symmetric equivalents) that ``skill`` does not
    refuse (:meth:`~rpo_framework.interfaces.Skill.refuse_subgoal`), and, when it refuses
    them all, its reason for the first."""
    T = goals @ invert(cloud.T_from_root)
    reasons = [skill.refuse_subgoal(Ti, cloud) for Ti in T]
    keep = [i for i, r in enumerate(reasons) if r is None]
    return T[keep], "" if keep else str(reasons[0])


def _finishable_proposals(spec: StepSpec, cloud: CloudState, ctx: SampleContext, n: int, oversample: int,
                          goals: np.ndarray, last_skill: Skill, stats: PlanStats) -> list[SkillParams]:
    """``n`` proposals for the last step but one from ``cloud``, those from whose child the
    last skill refuses not every goal pose first: the sampler is asked for batches of ``n``,
    ``n``, ``2n``, ``4n``, ... until ``n`` such proposals are in hand or ``oversample · n``
    were drawn; the rest are filled with the others in the order they came."""
    good: list[SkillParams] = []
    other: list[SkillParams] = []
    drawn, batch = 0, n
    while len(good) < n and drawn < oversample * n:
        got = list(spec.sampler.sample(cloud, spec.skill, ctx, min(batch, oversample * n - drawn)))
        if not got:
            break
        drawn += len(got)
        stats.proposals += len(got)
        for p in got:
            child = cloud.transformed(p.T_o, surface=ctx.target_surface)
            (good if len(_reachable_subgoals(goals, child, last_skill)[0]) else other).append(p)
        batch = max(n, drawn)
    return (good + other)[:n]


def _final_subgoal(subgoals: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One of a node's last-step subgoals (K, 4, 4, :func:`_reachable_subgoals`): the one
    that needs the smallest rotation, or, among those within :data:`GOAL_TIE_DEG` of it,
    one drawn with ``rng``.

    Two equivalents of a symmetric box often need the same rotation to within a hair, and
    which is smaller then depends on a settling tilt of 1e-4 rad; they may differ in
    reachability entirely (one needs the palms where the arm cannot go), so every node
    draws among the ties and the search sees all of them."""
    T = subgoals
    cos = np.clip((np.trace(T[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    angle = np.degrees(np.arccos(cos))
    ties = np.flatnonzero(angle <= angle.min() + GOAL_TIE_DEG)
    return T[int(ties[0] if len(ties) == 1 else rng.choice(ties))]


def _failed_precondition(preconditions: Sequence[Precondition], cloud: CloudState, ctx: SampleContext) -> str | None:
    for pre in preconditions:
        res = pre.check(cloud, ctx)
        if not res.ok:
            return f"{pre.name}: {res.reason}"
    return None


def _backtrack(final: PlanNode, steps: Sequence[StepSpec]) -> list[PlanStep]:
    out: list[PlanStep] = []
    node = final
    while node.parent is not None:
        out.append(PlanStep(skill=steps[node.step].skill.name, params=node.params, cloud_before=node.parent.cloud,
                            cloud_after=node.cloud, feasibility=node.feasibility))
        node = node.parent
    return out[::-1]
