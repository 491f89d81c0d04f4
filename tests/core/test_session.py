"""Session.execute: closed-loop execution with replanning, on scripted stand-ins for the
skills, the cameras and the planner (the real ones are tested in tests/skills and by
``rpo run`` in tests/test_run_cli.py)."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rpo_framework import session as session_mod
from rpo_framework.interfaces import CloudState, ExecutionResult, Feasibility, SkillParams
from rpo_framework.planner import Plan, PlanStats, PlanStep
from rpo_framework.geometry import make_transform
from rpo_framework.session import Session, locate
from rpo_framework.task import ExecutionSettings


def _cloud(offset=0.0):
    g = np.linspace(-0.03, 0.03, 7)
    pts = np.array(np.meshgrid(g, g, g)).reshape(3, -1).T * [1.0, 1.5, 0.8] + [0.4 + offset, 0.0, 0.05]
    return CloudState(points=pts, points_ds=pts[::3], T_from_root=np.eye(4), root_id=0, surface="table")


class _Skill:
    def __init__(self, name, results):
        self.name, self.results = name, list(results)

    def execute(self, params, cloud, backend, feasibility=None):
        return self.results.pop(0)


def _plan(names, cloud):
    steps = [PlanStep(skill=n, params=SkillParams(T_o=np.eye(4), T_pc={}), cloud_before=cloud, cloud_after=cloud,
                      feasibility=Feasibility.success()) for n in names]
    return Plan(found=True, steps=steps, stats=PlanStats(samples_per_step=[1] * len(names)))


def _session(monkeypatch, results, replan_found, seen_offset=0.05, **execution):
    names = [f"s{i}" for i in range(len(results))]
    skills = [_Skill(n, r) for n, r in zip(names, results)]
    task = SimpleNamespace(execution=ExecutionSettings(**execution), planner=SimpleNamespace(timeout_s=5, k_max=2),
                           surfaces=[], object=SimpleNamespace(start=SimpleNamespace(surface="table")))
    backend = SimpleNamespace(render=lambda: None, observe=None)
    steps = [SimpleNamespace(skill=s) for s in skills]
    sess = Session(task, None, backend, steps, seed=0)
    sess.T_des, sess.T_des_equivalent = np.eye(4), []
    looks = []

    def observe(surface=None, root_id=0):  # the object is further off at every look
        looks.append(root_id)
        return SimpleNamespace(surface_points={}), _cloud(seen_offset * len(looks))

    monkeypatch.setattr(sess, "observe_root", observe)
    calls = []

    def planner(cloud, T_des, specs, backend, **kw):
        calls.append(len(specs))
        if not replan_found:
            return Plan(found=False, steps=[], stats=PlanStats(samples_per_step=[0] * len(specs)))
        return _plan([s.skill.name for s in specs], cloud)

    monkeypatch.setattr(session_mod, "run_planner", planner)
    return sess, _plan(names, _cloud()), calls


ok = ExecutionResult(ok=True, error_cm=0.1, error_deg=0.1)
missed = ExecutionResult(ok=False, error_cm=5.0, error_deg=1.0, reason="pose error 5.0 cm / 1.0 deg")


def test_a_missed_step_is_tried_again_from_where_the_object_is(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[ok], [missed, ok], [ok]], replan_found=True)
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1, 1, 2] and [o.result.ok for o in out] == [True, False, True, True]
    assert calls == [2, 2, 1]  # off the plan before step 1; step 1 again with the rest; off again before 2
    assert [(r["before_step"], r["retry"]) for r in sess.replans] == [(1, False), (1, True), (2, False)]


def test_a_miss_of_the_last_step_is_tried_again_until_the_replans_run_out(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[ok], [missed, missed, missed, ok]], replan_found=True)
    out = sess.execute(plan)
    # one replan before step 1 (the object is off), then two retries: max_replans is 3
    assert [o.step for o in out] == [0, 1, 1, 1] and not out[-1].result.ok
    assert [r["retry"] for r in sess.replans] == [False, True, True]


def test_a_missed_first_step_is_tried_again(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[missed, ok]], replan_found=True)
    out = sess.execute(plan)
    assert [o.result.ok for o in out] == [False, True] and calls == [1]


def test_without_retries_a_missed_step_is_followed_by_the_replanned_rest(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[ok], [missed], [ok]], replan_found=True, retry_missed=False)
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1, 2] and [o.result.ok for o in out] == [True, False, True]
    assert calls == [2, 1]  # the object is off the plan before steps 1 and 2: the rest is planned anew
    assert [r["before_step"] for r in sess.replans] == [1, 2]


@pytest.mark.parametrize("retry", [True, False])
def test_a_missed_step_ends_the_execution_when_no_new_plan_is_found(monkeypatch, retry):
    sess, plan, calls = _session(monkeypatch, [[ok], [missed], [ok]], replan_found=False, retry_missed=retry)
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1]
    assert calls == ([2, 2] if retry else [2, 1])  # the step that missed with the rest, or the rest


@pytest.mark.parametrize("execution", [{"replan": False}, {"max_replans": 0}])
def test_without_replanning_a_missed_step_ends_the_execution(monkeypatch, execution):
    sess, plan, calls = _session(monkeypatch, [[ok], [missed], [ok]], replan_found=True, **execution)
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1] and calls == []


def test_an_object_out_of_view_stops_the_execution(monkeypatch):
    """A step drops the object off the table: the next look sees none of it. The execution
    stops there with the reason recorded, rather than registering an empty cloud."""
    sess, plan, calls = _session(monkeypatch, [[missed], [ok], [ok]], replan_found=True)
    empty = CloudState(points=np.zeros((0, 3)), points_ds=np.zeros((0, 3)), T_from_root=np.eye(4), root_id=1,
                       surface="table")
    monkeypatch.setattr(sess, "observe_root", lambda surface=None, root_id=0: (SimpleNamespace(surface_points={}), empty))
    out = sess.execute(plan)
    assert [o.step for o in out] == [0] and calls == []
    assert sess.replans == [{"before_step": 0, "lost": True, "seen_points": 0, "found": False}]  # its retry


def test_after_a_miss_the_object_is_looked_for_where_the_step_should_have_left_it_first():
    """A step turned a nearly cubic box a quarter turn but left it 3 cm off its subgoal. ICP
    from where the step started cannot find a quarter turn; from where it should have
    ended it finds the 3 cm."""
    before = _cloud()
    c = before.points.mean(axis=0)
    turn = make_transform(p=c) @ make_transform(R=Rotation.from_euler("z", 90, degrees=True).as_matrix()) \
        @ make_transform(p=-c)
    pts = before.points @ turn[:3, :3].T + turn[:3, 3]
    after = CloudState(points=pts, points_ds=pts[::3], T_from_root=turn, root_id=0, surface="table")
    seen = pts + [0.03, 0.0, 0.0]
    cloud, T, cm, deg = locate([after, before], seen)
    assert cloud is after and cm == pytest.approx(3.0, abs=0.2) and deg < 1.0
    assert np.allclose((T @ turn)[:3, :3], turn[:3, :3], atol=1e-2)  # what happened since the first look
