"""Session.execute: closed-loop execution with replanning, on scripted stand-ins for the
skills, the cameras and the planner (the real ones are tested in tests/skills and by
``rpo run`` in tests/test_run_cli.py)."""

from types import SimpleNamespace

import numpy as np
import pytest

from rpo_framework import session as session_mod
from rpo_framework.interfaces import CloudState, ExecutionResult, Feasibility, SkillParams
from rpo_framework.planner import Plan, PlanStats, PlanStep
from rpo_framework.session import Session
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


def test_a_missed_step_is_recovered_by_replanning_the_rest(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[ok], [missed], [ok]], replan_found=True)
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1, 2] and [o.result.ok for o in out] == [True, False, True]
    assert calls == [2, 1]  # the object is off the plan before steps 1 and 2: the rest is planned anew
    assert [r["before_step"] for r in sess.replans] == [1, 2]


def test_a_missed_step_ends_the_execution_when_no_new_plan_is_found(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[ok], [missed], [ok]], replan_found=False)
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1]
    assert calls == [2, 1]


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
    assert sess.replans == [{"before_step": 1, "lost": True, "seen_points": 0, "found": False}]
