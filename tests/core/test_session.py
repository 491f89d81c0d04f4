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
from rpo_framework.session import Session, locate, top_face
from rpo_framework.task import ExecutionSettings
from rpo_framework.task_settings import PlannerSettings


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


def _session(monkeypatch, results, replan_found, seen=(), **execution):
    """A session whose skills return ``results`` in turn and whose cameras see the box at
    x offsets ``seen`` (m from the planned start; the last one thereafter)."""
    names = [f"s{i}" for i in range(len(results))]
    skills = [_Skill(n, r) for n, r in zip(names, results)]
    task = SimpleNamespace(execution=ExecutionSettings(**execution), planner=PlannerSettings(timeout_s=5, k_max=2),
                           surfaces=[], object=SimpleNamespace(start=SimpleNamespace(surface="table")))
    backend = SimpleNamespace(render=lambda: None, observe=None)
    steps = [SimpleNamespace(skill=s) for s in skills]
    sess = Session(task, None, backend, steps, seed=0)
    sess.T_des, sess.T_des_equivalent = np.eye(4), []
    looks = []

    def observe(surface=None, root_id=0):
        looks.append(root_id)
        return SimpleNamespace(surface_points={}), _cloud(seen[min(len(looks), len(seen)) - 1] if seen else 0.0)

    monkeypatch.setattr(sess, "observe_root", observe)
    calls = []

    def planner(cloud, T_des, specs, backend, **kw):
        calls.append(len(specs))
        if not (replan_found(len(specs)) if callable(replan_found) else replan_found):
            return Plan(found=False, steps=[], stats=PlanStats(samples_per_step=[0] * len(specs)))
        return _plan([s.skill.name for s in specs], cloud)

    monkeypatch.setattr(session_mod, "run_planner", planner)
    sess.looks = looks
    return sess, _plan(names, _cloud()), calls


ok = ExecutionResult(ok=True, error_cm=0.1, error_deg=0.1)
missed = ExecutionResult(ok=False, error_cm=5.0, error_deg=1.0, reason="pose error 5.0 cm / 1.0 deg")


def _retries(sess):
    return [(r["before_step"], r["retry"]) for r in sess.replans]


def test_the_object_seen_where_the_plan_expects_it_runs_the_plan(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[ok], [ok], [ok]], replan_found=True, seen=[0.0])
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1, 2] and calls == [] and sess.replans == []
    assert len(sess.looks) == 3  # after every step, the last one too


def test_a_step_seen_to_have_missed_is_left_to_the_rest_when_it_can_mend_it(monkeypatch):
    # the skill says all went well: what the cameras see decides (5 cm > success_cm 3)
    sess, plan, calls = _session(monkeypatch, [[ok], [ok], [ok]], replan_found=True, seen=[0.05])
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1, 2] and calls == [2] and _retries(sess) == [(1, False)]


def test_a_step_seen_to_have_missed_is_tried_again_when_the_rest_cannot_mend_it(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[ok, ok], [ok], [ok]], replan_found=lambda n: n == 3, seen=[0.05])
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 0, 1, 2]
    assert calls == [2, 3] and _retries(sess) == [(1, False), (0, True)]  # the rest, then step 0 with it


def test_a_smaller_offset_replans_the_rest(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[ok], [ok], [ok]], replan_found=True, seen=[0.02])
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1, 2]
    assert calls == [2] and _retries(sess) == [(1, False)]  # 2 cm: more than replan_cm 1.5, less than 3


def test_a_miss_of_the_last_step_is_tried_again(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[ok], [ok, ok]], replan_found=True, seen=[0.0, 0.05])
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1, 1] and calls == [1] and _retries(sess) == [(1, True)]


def test_retries_stop_when_the_replans_run_out(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[missed] * 4, [ok]], replan_found=lambda n: n == 2,
                                 seen=[0.05, 0.10, 0.15])
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 0]  # the third replan (max_replans) finds no rest: the miss ends it
    assert _retries(sess) == [(1, False), (0, True), (1, False)]


def test_a_miss_that_nothing_mends_ends_the_execution(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[ok], [ok]], replan_found=False, seen=[0.05])
    out = sess.execute(plan)
    assert [o.step for o in out] == [0] and calls == [1, 2]


def test_without_retries_an_offset_replans_the_rest_and_a_miss_without_a_plan_ends_it(monkeypatch):
    sess, plan, calls = _session(monkeypatch, [[ok], [missed], [ok]], replan_found=True, seen=[0.05, 0.10],
                                 retry_missed=False)
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1, 2] and calls == [2, 1] and _retries(sess) == [(1, False), (2, False)]
    sess, plan, calls = _session(monkeypatch, [[ok], [missed], [ok]], replan_found=False, seen=[0.0, 0.05],
                                 retry_missed=False)
    assert [o.step for o in sess.execute(plan)] == [0, 1] and calls == [1]


@pytest.mark.parametrize("execution", [{"replan": False}, {"max_replans": 0}])
def test_without_replanning_a_missed_step_ends_the_execution(monkeypatch, execution):
    sess, plan, calls = _session(monkeypatch, [[ok], [missed], [ok]], replan_found=True, seen=[0.05], **execution)
    out = sess.execute(plan)
    assert [o.step for o in out] == [0, 1] and calls == [] and sess.looks == []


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


def _turned(cloud, axis, deg=90.0):
    """``cloud`` turned about its centroid (a world axis), lowered or raised to rest on the
    same floor."""
    c = cloud.points.mean(axis=0)
    T = make_transform(p=c) @ make_transform(R=Rotation.from_euler(axis, deg, degrees=True).as_matrix()) \
        @ make_transform(p=-c)
    pts = cloud.points @ T[:3, :3].T + T[:3, 3]
    lift = cloud.points[:, 2].min() - pts[:, 2].min()
    T[2, 3] += lift
    pts[:, 2] += lift
    return CloudState(points=pts, points_ds=pts[::3], T_from_root=T, root_id=0, surface="table")


def test_after_a_miss_the_object_is_looked_for_where_the_step_should_have_left_it_first():
    """A step turned the box a quarter turn about the vertical but left it 3 cm off its
    subgoal. ICP from where the step started cannot find a quarter turn; from where it
    should have ended it finds the 3 cm."""
    before = _cloud()
    after = _turned(before, "z")
    cloud, T, cm, deg = locate([after, before], after.points + [0.03, 0.0, 0.0])
    assert cloud is after and cm == pytest.approx(3.0, abs=0.2) and deg < 1.0
    assert np.allclose((T @ after.T_from_root)[:3, :3], after.T_from_root[:3, :3], atol=1e-2)


@pytest.mark.parametrize("turned", [True, False])
def test_whether_a_box_was_tipped_is_told_by_the_height_of_its_top(turned):
    """A tip onto another face: the box is 4.8 cm high before and 9 cm after. Whichever
    happened, the guess with the same top is chosen, even though ICP of the other fits
    too (the wrong one is the guess listed first when the box stayed put)."""
    before = _cloud()
    after = _turned(before, "x")
    seen = (after if turned else before).points + [0.02, 0.01, 0.0]
    cloud, T, cm, deg = locate([after, before], seen)
    assert cloud is (after if turned else before)
    assert cm == pytest.approx(np.hypot(2.0, 1.0), abs=0.3) and deg < 1.0


def test_the_top_height_of_a_noisy_box_is_its_top_face():
    rng = np.random.default_rng(0)
    g = np.linspace(-0.03, 0.03, 25)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    top = 0.08
    faces = [np.c_[u, v, np.full_like(u, top)]]  # the top, and four sides 0.02-0.08 m high
    for sign in (-1, 1):
        faces += [np.c_[np.full_like(u, 0.03 * sign), u, 0.05 + v], np.c_[u, np.full_like(u, 0.03 * sign), 0.05 + v]]
    box = np.concatenate(faces)
    noisy = box + rng.normal(0.0, 0.0025, box.shape)
    height, share = top_face(noisy)
    assert height == pytest.approx(top, abs=0.0015) and share > 0.1
    assert noisy[:, 2].max() > top + 0.004  # the highest point is not
