"""Test doubles for the planner: deterministic skills, samplers and preconditions.

They live in tests only; they stand in for a simulator so Algorithm 1 can be tested alone.
"""

from __future__ import annotations

import numpy as np

from rpo_framework import hookimpl
from rpo_framework.geometry import se2_transform
from rpo_framework.interfaces import (FailureMode, Feasibility, Precondition, PreconditionResult, Sampler, Skill,
                                      SkillParams)


class PlanarSkill(Skill):
    """Feasible iff the subgoal keeps the cloud's centroid inside a disc of ``reach``
    around the origin; the rejection reason cycles through modes to test the counters."""

    name = "planar"
    arms = ("right",)
    subgoal_space = "SE2"

    def __init__(self, reach: float = 0.5, fail_pattern=None, **kw):
        super().__init__(**kw)
        self.reach = reach
        self.fail_pattern = list(fail_pattern or [])
        self.calls = 0

    def feasible(self, params, cloud, backend):
        self.calls += 1
        if self.fail_pattern:
            mode = self.fail_pattern[(self.calls - 1) % len(self.fail_pattern)]
            if mode is not None:
                return Feasibility.failure(mode, "scripted", stage=1 if mode != FailureMode.INFEASIBLE_PATH else 2)
        c = (params.T_o[:3, :3] @ cloud.points.mean(0)) + params.T_o[:3, 3]
        if np.linalg.norm(c[:2]) > self.reach:
            return Feasibility.failure(FailureMode.COLLIDING_GOAL, "out of reach", stage=1)
        return Feasibility.success()

    def execute(self, params, cloud, backend, feasibility=None):
        raise AssertionError("not used in planner tests")


class RandomPlanarSampler(Sampler):
    """Uniform SE(2) moves of up to ``step`` metres and ±``angle`` rad."""

    name = "random_planar"

    def __init__(self, step: float = 0.2, angle: float = 0.5, **kw):
        super().__init__(**kw)
        self.step, self.angle = step, angle
        self.batches: list[int] = []

    def sample(self, cloud, skill, context, n):
        self.batches.append(n)
        out = []
        for _ in range(n):
            x, y = context.rng.uniform(-self.step, self.step, 2)
            th = context.rng.uniform(-self.angle, self.angle)
            out.append(SkillParams(T_o=se2_transform(x, y, th), T_pc={"right": np.eye(4)}))
        return out


class SlowSampler(RandomPlanarSampler):
    name = "slow"

    def sample(self, cloud, skill, context, n):
        import time

        time.sleep(0.05)
        return super().sample(cloud, skill, context, n)


class RightHalf(Precondition):
    """Cloud centroid has y <= ``y_max``."""

    name = "right_half"

    def check(self, cloud, context):
        y = float(cloud.points.mean(0)[1])
        ymax = self.settings.get("y_max", 0.0)
        return PreconditionResult(y <= ymax, f"centroid y {y:.3f} > {ymax}")


@hookimpl
def rpo_register_skills():
    return [PlanarSkill]


@hookimpl
def rpo_register_samplers():
    return [RandomPlanarSampler, SlowSampler]


@hookimpl
def rpo_register_preconditions():
    return [RightHalf]


class NullBackend:
    """A backend double that can only be named (for task validation tests)."""

    name = "null"


@hookimpl
def rpo_register_backends():
    return [NullBackend]
