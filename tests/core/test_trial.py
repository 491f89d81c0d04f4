"""The shared single-skill trial (rpo_framework/trial.py) and the per-object cache, on doubles."""

from __future__ import annotations

import numpy as np
import pytest

from rpo_framework.cloud_cache import RootCache
from rpo_framework.geometry import make_transform
from rpo_framework.interfaces import (CloudState, ExecutionResult, FailureMode, Feasibility, Observation, SampleContext,
                                      Sampler, Skill, SkillParams)
from rpo_framework.trial import SUCCESS_CM, SUCCESS_DEG, TrialResult, attempt, failure_key


class _Backend:
    """Only the object's pose: an execution moves it by the subgoal plus ``slip``."""

    def __init__(self):
        self.pose = make_transform(p=[0.4, 0.0, 0.13])
        self.restores = 0

    def object_pose(self):
        return self.pose.copy()

    def restore(self):
        self.restores += 1
        self.pose = make_transform(p=[0.4, 0.0, 0.13])


class _Skill(Skill):
    name = "scripted"
    arms = ("right",)
    subgoal_space = "SE2"

    def __init__(self, verdicts, slip=(0.0, 0.0, 0.0), fail_on_check=None):
        super().__init__()
        self.verdicts, self.slip, self.fail_on_check = list(verdicts), slip, fail_on_check
        self.checked, self.executed = [], []

    def feasible(self, params, cloud, backend):
        k = len(self.checked)
        if k == self.fail_on_check:
            raise RuntimeError("check crashed")
        self.checked.append(params.info["k"])
        mode = self.verdicts[k]
        return Feasibility.success() if mode is None else Feasibility.failure(mode, "scripted", stage=1)

    def execute(self, params, cloud, backend, feasibility=None):
        self.executed.append(params.info["k"])
        backend.pose = make_transform(p=self.slip) @ params.T_o @ backend.pose
        return ExecutionResult(ok=True, contact_kept=True, reason="")


class _Sampler(Sampler):
    name = "scripted"

    def __init__(self, count=None):
        super().__init__()
        self.count = count

    def sample(self, cloud, skill, context, n):
        m = n if self.count is None else self.count
        return [SkillParams(T_o=make_transform(p=[0.01 * k, 0.0, 0.0]), T_pc={}, info={"k": k}) for k in range(m)]


def _cloud():
    P = np.random.default_rng(0).uniform(-0.03, 0.03, (50, 3)) + [0.4, 0.0, 0.13]
    return CloudState.from_observation(Observation(P, P[:10], {}), root_id=3, surface="table")


def _ctx():
    return SampleContext(step=0, last=False, rng=np.random.default_rng(0))


C, G, I = FailureMode.COLLIDING_START, FailureMode.COLLIDING_GOAL, FailureMode.INFEASIBLE_PATH


def test_checks_in_order_and_executes_the_first_feasible():
    skill, backend = _Skill([C, I, None, None, G]), _Backend()
    r = attempt(skill, _Sampler(), _cloud(), backend, _ctx(), 5)
    assert skill.checked == [0, 1, 2] and skill.executed == [2]  # no check after the first feasible one
    assert r.sampled and len(r.proposals) == 5 and r.missing == 0
    assert [c.index for c in r.checks] == [0, 1, 2] and [c.index for c in r.feasible] == [2]
    assert r.failures == {"colliding_start": 1, "infeasible_path": 1}
    ex = r.execution
    assert ex.check.index == 2 and ex.params.info["k"] == 2
    np.testing.assert_allclose(ex.achieved, ex.params.T_o, atol=1e-12)
    cm, deg = ex.error
    assert cm == pytest.approx(0.0, abs=1e-9) and deg == pytest.approx(0.0, abs=1e-6)
    assert ex.reached() and r.check_seconds >= 0 and r.sample_seconds >= 0


def test_measures_against_the_requested_subgoal():
    backend = _Backend()
    r = attempt(_Skill([None], slip=(0.0, 0.04, 0.0)), _Sampler(), _cloud(), backend, _ctx(), 1)
    cm, _ = r.execution.error
    assert cm == pytest.approx(4.0) and not r.execution.reached() and r.execution.reached(4.5, SUCCESS_DEG)
    assert (SUCCESS_CM, SUCCESS_DEG) == (3.0, 20.0)


def test_no_feasible_proposal_and_missing_proposals():
    r = attempt(_Skill([C, C]), _Sampler(count=2), _cloud(), _Backend(), _ctx(), 4)
    assert r.missing == 2 and not r.executed and r.execution is None and r.failures == {"colliding_start": 2}
    r = attempt(_Skill([]), _Sampler(count=9), _cloud(), _Backend(), _ctx(), 0)
    assert r.proposals == [] and r.checks == []


def test_check_all_and_several_executions_with_a_reset_before_each():
    skill, backend = _Skill([None, C, None, None, I]), _Backend()
    r = attempt(skill, _Sampler(), _cloud(), backend, _ctx(), 5, executions=2, check_all=True,
                before_execution=backend.restore)
    assert skill.checked == [0, 1, 2, 3, 4] and skill.executed == [0, 2] and backend.restores == 2
    assert len(r.feasible) == 3 and [e.check.index for e in r.executions] == [0, 2]
    assert all(e.reached() for e in r.executions)  # each measured from the restored start


def test_a_result_passed_in_keeps_what_was_done_when_a_plugin_raises():
    trial = TrialResult(requested=4)
    with pytest.raises(RuntimeError, match="check crashed"):
        attempt(_Skill([C, I, None], fail_on_check=2), _Sampler(), _cloud(), _Backend(), _ctx(), 4, result=trial)
    assert trial.sampled and len(trial.checks) == 2 and trial.failures == {"colliding_start": 1, "infeasible_path": 1}


def test_failure_key():
    assert failure_key(Feasibility.failure(G, "x", 1)) == "colliding_goal"
    assert failure_key(Feasibility(ok=False)) == "infeasible"


def test_cloud_state_from_observation():
    obs = Observation(np.ones((5, 3)), np.zeros((2, 3)), {"table": np.zeros((1, 3))})
    c = CloudState.from_observation(obs, root_id=7, surface="shelf")
    assert c.points is obs.object_points and c.points_ds is obs.object_points_ds
    np.testing.assert_array_equal(c.T_from_root, np.eye(4))
    assert (c.root_id, c.surface) == (7, "shelf")
    assert CloudState.from_observation(obs).root_id == 0 and CloudState.from_observation(obs).surface is None


def test_root_cache_computes_once_per_observed_object_in_its_root_frame():
    cache: RootCache = RootCache(2)
    calls = []

    def make(points):
        calls.append(points.copy())
        return len(calls)

    root = _cloud()
    moved = root.transformed(make_transform(p=[0.1, 0.2, 0.0]))
    assert cache.get(root, make) == 1 and cache.get(moved, make) == 1  # the same observed object
    np.testing.assert_allclose(calls[0], root.points)
    other = CloudState.from_observation(Observation(root.points + 1.0, root.points_ds, {}), root_id=3)
    third = CloudState.from_observation(Observation(root.points + 2.0, root.points_ds, {}), root_id=3)
    assert cache.get(other, make) == 2
    assert cache.get(root, make) == 1  # used last: kept when a third object comes
    assert cache.get(third, make) == 3 and len(cache) == 2
    assert cache.get(root, make) == 1 and cache.get(other, make) == 4  # other was dropped (least recently used)
    with pytest.raises(ValueError):
        RootCache(0)
