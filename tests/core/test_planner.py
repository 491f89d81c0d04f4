"""Algorithm 1 with test doubles (tests/plugins/doubles.py)."""

import time

import numpy as np
import pytest

from doubles import PlanarSkill, RandomPlanarSampler, RightHalf, SlowSampler
from rpo_framework.geometry import pose_error, se2_transform
from rpo_framework.interfaces import CloudState, FailureMode, SkillParams
from rpo_framework.planner import StepSpec, plan


def cube_cloud(center=(0.1, -0.1, 0.1)):
    g = np.linspace(-0.02, 0.02, 5)
    pts = np.array(np.meshgrid(g, g, g)).reshape(3, -1).T + np.asarray(center)
    return CloudState(points=pts, points_ds=pts[:20], T_from_root=np.eye(4))


def specs(n, **skill_kw):
    return [StepSpec(skill=PlanarSkill(**skill_kw), sampler=RandomPlanarSampler()) for _ in range(n)]


@pytest.mark.parametrize("n_steps", [1, 2, 5])
def test_found_plan_composes_to_goal(n_steps):
    T_des = se2_transform(0.15, 0.1, 0.3)
    result = plan(cube_cloud(), T_des, specs(n_steps), None, k_max=10, timeout_s=10, rng=np.random.default_rng(1))
    assert result.found
    assert len(result.steps) == n_steps
    cm, deg = pose_error(result.total_transform(), T_des)
    assert cm < 1e-6 and deg < 1e-6
    # each step's cloud is the previous one moved by its subgoal
    for a, b in zip(result.steps, result.steps[1:]):
        np.testing.assert_allclose(a.cloud_after.points, b.cloud_before.points)
    final = result.steps[-1].cloud_after
    np.testing.assert_allclose(final.T_from_root, T_des, atol=1e-9)


def test_k_max_is_respected_per_step():
    k_max = 4
    seen = []
    T_des = se2_transform(5.0, 0, 0)  # unreachable: the search never ends before the timeout
    steps = specs(3)
    prev = [0]

    def progress(info):
        seen.append(info["samples"] - prev[0])
        prev[0] = info["samples"]

    result = plan(cube_cloud(), T_des, steps, None, k_max=k_max, timeout_s=0.3, rng=np.random.default_rng(0),
                  progress=progress)
    assert not result.found
    assert seen and max(seen) <= k_max
    for s in steps:
        assert all(n <= k_max for n in s.sampler.batches)
    assert all(n <= k_max * result.stats.passes for n in result.stats.samples_per_step)


def test_timeout_is_honoured_within_one_second():
    T_des = se2_transform(5.0, 0, 0)
    steps = [StepSpec(skill=PlanarSkill(), sampler=SlowSampler()) for _ in range(2)]
    t0 = time.perf_counter()
    result = plan(cube_cloud(), T_des, steps, None, k_max=10, timeout_s=1.0, rng=np.random.default_rng(0))
    elapsed = time.perf_counter() - t0
    assert not result.found and result.stats.timed_out and result.reason == "timeout"
    assert elapsed < 2.0


def test_same_seed_same_plan_and_different_seed_differs():
    T_des = se2_transform(0.1, 0.1, 0.2)
    a = plan(cube_cloud(), T_des, specs(3), None, rng=np.random.default_rng(7))
    b = plan(cube_cloud(), T_des, specs(3), None, rng=np.random.default_rng(7))
    c = plan(cube_cloud(), T_des, specs(3), None, rng=np.random.default_rng(8))
    assert a.found and b.found and c.found
    for x, y in zip(a.steps, b.steps):
        np.testing.assert_array_equal(x.params.T_o, y.params.T_o)
    assert any(not np.allclose(x.params.T_o, y.params.T_o) for x, y in zip(a.steps, c.steps))
    assert a.stats.samples_per_step == b.stats.samples_per_step


def test_failure_modes_are_counted():
    pattern = [FailureMode.COLLIDING_START, FailureMode.COLLIDING_GOAL, FailureMode.INFEASIBLE_PATH]
    steps = [StepSpec(skill=PlanarSkill(fail_pattern=pattern), sampler=RandomPlanarSampler())]
    result = plan(cube_cloud(), np.eye(4), steps, None, k_max=6, timeout_s=0.2, rng=np.random.default_rng(0))
    assert not result.found
    f = result.stats.failures
    total = sum(f[m] for m in pattern)
    assert total == steps[0].skill.calls == result.stats.checks_stage1
    assert abs(f[FailureMode.COLLIDING_START] - f[FailureMode.INFEASIBLE_PATH]) <= 1
    assert result.stats.checks_stage2 == f[FailureMode.INFEASIBLE_PATH]


def test_preconditions_reject_nodes_and_are_counted():
    # the cloud starts at y = -0.1; the second step requires y <= -0.5, which no child can reach
    steps = specs(2)
    steps[1].preconditions = [RightHalf(y_max=-0.5)]
    result = plan(cube_cloud(), se2_transform(0.0, 0.05, 0), steps, None, k_max=5, timeout_s=0.3,
                  rng=np.random.default_rng(0))
    assert not result.found
    assert result.stats.failures[FailureMode.PRECONDITION] == result.stats.samples_per_step[1] > 0


def test_final_step_uses_analytic_subgoal_and_restarts():
    # reach 0.3 around origin; start centroid at (0.1,-0.1); goal move +0.15 in x
    T_des = se2_transform(0.15, 0.0, 0.0)
    result = plan(cube_cloud(), T_des, specs(2, reach=0.3), None, k_max=3, timeout_s=5, rng=np.random.default_rng(3))
    assert result.found
    T1, T2 = result.steps[0].params.T_o, result.steps[1].params.T_o
    np.testing.assert_allclose(T2 @ T1, T_des, atol=1e-9)


def test_final_step_aims_at_the_equivalent_goal_nearest_in_rotation():
    # a goal turned by 170 deg, and an equivalent one (the object's half-turn symmetry)
    # that needs only 10 deg: the plan ends at the equivalent one
    T_des = se2_transform(0.1, 0.0, np.radians(170))
    T_alt = se2_transform(0.1, 0.0, np.radians(-10))
    result = plan(cube_cloud(), T_des, specs(1), None, k_max=3, timeout_s=5, rng=np.random.default_rng(3),
                  goal_alternatives=[T_alt])
    assert result.found
    cm, deg = pose_error(result.total_transform(), T_alt)
    assert cm < 1e-6 and deg < 1e-6
    # without the alternative the plan reaches the nominal goal
    nominal = plan(cube_cloud(), T_des, specs(1), None, k_max=3, timeout_s=5, rng=np.random.default_rng(3))
    assert pose_error(nominal.total_transform(), T_des)[1] < 1e-6


def test_empty_skeleton_is_an_error():
    with pytest.raises(ValueError):
        plan(cube_cloud(), np.eye(4), [], None)


def test_last_step_draws_among_goal_alternatives_that_tie():
    """Two symmetric goal equivalents within a hair of the same rotation are both drawn (a
    1e-4 rad settling tilt must not decide which the search may use); a clear winner is
    always taken."""
    from rpo_framework.geometry import make_transform, rotation_about
    from rpo_framework.planner import _final_subgoal

    a = make_transform(rotation_about([0, 1, 0], np.radians(98.0)), [0.1, 0, 0])
    b = make_transform(rotation_about([1, 0, 0], np.radians(98.0 + 1e-4)), [0.1, 0, 0])
    far = make_transform(rotation_about([0, 0, 1], np.radians(150.0)), [0.1, 0, 0])
    rng = np.random.default_rng(0)
    picks = [_final_subgoal(np.stack([a, b, far]), rng) for _ in range(40)]
    hits = {int(np.argmin([np.abs(p - g).max() for g in (a, b, far)])) for p in picks}
    assert hits == {0, 1}
    near = make_transform(rotation_about([0, 1, 0], np.radians(10.0)), [0.1, 0, 0])
    assert all(np.allclose(_final_subgoal(np.stack([a, near]), rng), near) for _ in range(10))


class Refusing(PlanarSkill):
    """A planar skill that refuses the subgoals ``refuse(T_o)`` names (and records any it is
    asked to check anyway)."""

    def __init__(self, refuse, **kw):
        super().__init__(**kw)
        self.refuse, self.checked_refused = refuse, 0

    def refuse_subgoal(self, T_o, cloud):
        return "refused" if self.refuse(T_o) else None

    def feasible(self, params, cloud, backend):
        self.checked_refused += int(self.refuse(params.T_o))
        return super().feasible(params, cloud, backend)


def _yaw(T):
    return abs(float(np.arctan2(T[1, 0], T[0, 0])))


def test_nodes_the_last_skill_cannot_finish_are_not_kept():
    """A child of the last step but one from which the last skill refuses every goal pose
    is dropped and counted; the last step never samples for such a node."""
    last = Refusing(lambda T: _yaw(T) > 0.1)
    steps = [StepSpec(skill=PlanarSkill(), sampler=RandomPlanarSampler(angle=0.5)),
             StepSpec(skill=last, sampler=RandomPlanarSampler())]
    result = plan(cube_cloud(), se2_transform(0.05, 0.0, 0.0), steps, None, k_max=10, timeout_s=10,
                  rng=np.random.default_rng(0))
    assert result.found
    assert result.stats.dead_ends > 0 and result.stats.as_dict()["dead_ends"] == result.stats.dead_ends
    assert last.checked_refused == 0 and last.calls > 0
    assert _yaw(result.steps[-1].params.T_o) <= 0.1


def test_a_goal_the_only_skill_refuses_fails_at_once_with_its_reason():
    steps = [StepSpec(skill=Refusing(lambda T: _yaw(T) > 0.1), sampler=RandomPlanarSampler())]
    result = plan(cube_cloud(), se2_transform(0.05, 0.0, 1.0), steps, None, k_max=10, timeout_s=10,
                  rng=np.random.default_rng(0))
    assert not result.found and not result.stats.timed_out
    assert result.reason == "planar cannot reach the goal from the start: refused"
    assert result.stats.samples == 0


def test_last_step_aims_only_at_goal_poses_the_skill_does_not_refuse():
    """The goal equivalent nearest in rotation is refused (it needs +x motion here): the
    plan ends at the other one."""
    T_near = se2_transform(0.1, 0.0, np.radians(10))
    T_far = se2_transform(-0.1, 0.0, np.radians(170))
    steps = [StepSpec(skill=Refusing(lambda T: T[0, 3] > 0.05), sampler=RandomPlanarSampler())]
    result = plan(cube_cloud(), T_near, steps, None, k_max=3, timeout_s=5, rng=np.random.default_rng(3),
                  goal_alternatives=[T_far])
    assert result.found
    cm, deg = pose_error(result.total_transform(), T_far)
    assert cm < 1e-6 and deg < 1e-6


class EveryFifthStraight(RandomPlanarSampler):
    """Moves of which only every fifth keeps the yaw (the others turn 0.5 rad)."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.drawn = 0

    def sample(self, cloud, skill, context, n):
        out = []
        for p in super().sample(cloud, skill, context, n):
            self.drawn += 1
            th = 0.0 if self.drawn % 5 == 0 else 0.5
            out.append(SkillParams(T_o=se2_transform(*p.T_o[:2, 3], th), T_pc=p.T_pc))
        return out


@pytest.mark.parametrize("oversample", [1, 5])
def test_dead_end_oversample_keeps_finishable_proposals_first(oversample):
    """On the last step but one the planner asks for up to ``dead_end_oversample`` times the
    proposals and keeps first those the last skill can finish from: with one in five
    finishable and up to five times as many asked, no feasible child is a dead end."""
    first = EveryFifthStraight(step=0.05)
    steps = [StepSpec(skill=PlanarSkill(), sampler=first),
             StepSpec(skill=Refusing(lambda T: _yaw(T) > 0.1), sampler=RandomPlanarSampler())]
    result = plan(cube_cloud(), se2_transform(0.02, 0.0, 0.0), steps, None, k_max=10, timeout_s=10,
                  rng=np.random.default_rng(0), dead_end_oversample=oversample)
    assert result.found
    # asked in batches of n, n, 2n, ... until n finishable are in hand or 5n were drawn
    if oversample == 5:
        assert first.batches[:4] == [10, 10, 20, 10]
    else:
        assert first.batches[0] == 10
    assert result.stats.proposals >= first.drawn
    if oversample == 5:
        assert result.stats.dead_ends == 0
    else:
        assert result.stats.dead_ends > 0
    assert _yaw(result.steps[0].params.T_o) == 0.0


def test_samples_stop_at_the_feasible_last_step():
    """Samples are counted as Algorithm 1 draws them, one at a time: the pass that finds the
    plan counts the last step's pops up to the feasible one, not the rest of its batch."""
    T_des = se2_transform(0.05, 0.0, 0.0)
    at_once = plan(cube_cloud(), T_des, specs(1), None, k_max=10, timeout_s=5, rng=np.random.default_rng(0))
    assert at_once.found and at_once.stats.samples == 1
    steps = [StepSpec(skill=PlanarSkill(fail_pattern=[FailureMode.COLLIDING_START, FailureMode.COLLIDING_GOAL, None]),
                      sampler=RandomPlanarSampler())]
    third = plan(cube_cloud(), T_des, steps, None, k_max=10, timeout_s=5, rng=np.random.default_rng(0))
    assert third.found and third.stats.samples == 3 and sum(third.stats.failures.values()) == 2
    # an earlier step keeps all its pops: its feasible children all join the next buffer
    two = plan(cube_cloud(), T_des, specs(2), None, k_max=10, timeout_s=5, rng=np.random.default_rng(0))
    assert two.found and two.stats.samples_per_step == [10, 1]


class _Never:
    name = "never"

    def __init__(self):
        self.calls = 0

    def check(self, cloud, context):
        from rpo_framework.interfaces import PreconditionResult

        self.calls += 1
        return PreconditionResult(False, "object is nowhere near")


def test_a_start_the_first_step_refuses_fails_at_once_with_the_preconditions_reason():
    """The start is the only node the first step pops: a precondition that refuses it is
    not asked again for the whole budget (before, every pass popped it K_max times)."""
    never = _Never()
    steps = [StepSpec(skill=PlanarSkill(), sampler=RandomPlanarSampler(), preconditions=[never]),
             StepSpec(skill=PlanarSkill(), sampler=RandomPlanarSampler())]
    result = plan(cube_cloud(), se2_transform(0.05, 0.0, 0.0), steps, None, k_max=10, timeout_s=10,
                  rng=np.random.default_rng(0))
    assert not result.found and not result.stats.timed_out
    assert result.reason == "the start fails a precondition of planar: never: object is nowhere near"
    assert never.calls == 1 and result.stats.samples == 0
