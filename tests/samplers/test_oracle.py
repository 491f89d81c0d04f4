"""The oracle sampler's envelope: absolute pulls at any yaw, grasps on either axis with
palm angles over the full circle, flips, and (with a backend) reachable palms only."""

import numpy as np
import pytest

from rpo_framework.geometry import transform_points
from rpo_framework.interfaces import CloudState, SampleContext
from rpo_framework.scene import Surface
from rpo_framework.task import parse_task
from rpo_plugins.samplers.oracle import OracleSampler
from test_heuristic import FakeSkill, box_cloud, table_cloud

GRASP = FakeSkill("grasp_reorient", ("left", "right"), "SE3")


def ctx(seed=0, backend=None):
    table = Surface(name="table", kind="table")
    return SampleContext(step=0, last=False, rng=np.random.default_rng(seed), surfaces={"table": table},
                         surface_points={"table": table_cloud()}, backend=backend)


def state(pts, root_id=1):
    return CloudState(points=pts, points_ds=pts[:100], T_from_root=np.eye(4), root_id=root_id, surface="table")


def test_pulls_reach_absolute_targets_at_any_yaw():
    pts = box_cloud()
    out = OracleSampler().sample(state(pts), FakeSkill("pull_right", ("right",), "SE2"), ctx(1), 200)
    assert len(out) == 200
    yaws = np.degrees([np.arctan2(p.T_o[1, 0], p.T_o[0, 0]) for p in out])
    assert yaws.min() < -160 and yaws.max() > 160
    centres = np.array([transform_points(p.T_o, pts).mean(0) for p in out])
    assert np.ptp(centres[:, 0]) > 0.25 and np.ptp(centres[:, 1]) > 0.5  # the workspace, not 12 cm around
    np.testing.assert_allclose(centres[:, 2], pts.mean(0)[2], atol=1e-9)


def test_grasps_use_both_axes_full_palm_angles_and_flips():
    pts = box_cloud(size=(0.07, 0.08, 0.10), yaw=0.3)
    out = OracleSampler(flip_prob=0.3).sample(state(pts), GRASP, ctx(2), 150)
    assert len(out) >= 100
    axes = {p.info["grasp_axis"] for p in out}
    assert len(axes) == 2  # either pair of side faces
    fronts = np.array([T[:3, 2] for p in out for T in p.T_pc.values()])
    assert (fronts[:, 2] > -0.3).sum() > 10  # far outside the old 50 degree cone about a down axis
    downs = [p.T_o[:3, :3].T @ [0, 0, -1.0] for p in out]
    assert any(d[2] > 0.9 for d in downs)  # flips: the top face ends down
    for p in out:  # antipodal pads, each palm clear of the table at both ends
        left, right = p.T_pc["left"], p.T_pc["right"]
        np.testing.assert_allclose(left[:3, 1], -right[:3, 1], atol=1e-9)
        d = left[:3, 3] - right[:3, 3]
        assert np.linalg.norm(np.cross(d, left[:3, 1])) < 1e-6


def test_grasp_turns_may_keep_the_face_that_is_down():
    pts = box_cloud(size=(0.07, 0.08, 0.10), yaw=0.3)
    out = OracleSampler(flip_prob=0.0, keep_prob=0.5).sample(state(pts), GRASP, ctx(3), 120)
    downs = np.array([p.T_o[:3, :3].T @ [0, 0, -1.0] for p in out])
    kept = downs[:, 2] < -0.99  # the face that was down is down again (a lift, a yaw, a re-place)
    assert 40 < kept.sum() < 80 and np.all(np.abs(downs[~kept, 2]) < 0.05)  # the rest: quarter turns
    assert [p.info["turn"] == "keep" for p in out] == list(kept)
    for p in np.asarray(out, dtype=object)[kept]:
        np.testing.assert_allclose(transform_points(p.T_o, pts)[:, 2].min(), pts[:, 2].min(), atol=2e-3)
    none = OracleSampler(flip_prob=0.0, keep_prob=0.0).sample(state(pts), GRASP, ctx(3), 40)
    assert all(abs((p.T_o[:3, :3].T @ [0, 0, -1.0])[2]) < 0.05 for p in none)


@pytest.fixture(scope="module")
def backend():
    from rpo_framework.registry import get_registry

    task = parse_task({"name": "oracle_test", "surfaces": [{"name": "table", "kind": "table"}],
                       "object": {"shape": {"type": "cuboid", "size": [0.07, 0.08, 0.09]},
                                  "start": {"surface": "table", "xy": [0.38, 0.0], "yaw_deg": 20}},
                       "goal": {"relative": {"xyz": [0, 0, 0]}}, "skeleton": ["grasp_reorient"]})
    b = get_registry().create("backend", "pybullet")
    b.build_scene(task)
    yield b
    b.close()


def test_with_a_backend_every_palm_is_reachable_at_start_and_goal(backend):
    obs = backend.observe()
    cloud = CloudState(points=obs.object_points, points_ds=obs.object_points_ds, T_from_root=np.eye(4),
                       root_id=5, surface="table")
    c = SampleContext(step=0, last=False, rng=np.random.default_rng(3), surfaces=backend.surfaces(),
                      surface_points=obs.surface_points, backend=backend)
    sampler = OracleSampler()
    out = sampler.sample(cloud, GRASP, c, 8)
    assert len(out) >= 4
    robot = backend.robot
    home = np.asarray(robot.home(), float)
    for p in out:
        for arm, T in p.T_pc.items():
            for target in (T, p.T_o @ T):
                q = robot.ik(arm, target, seed=home[robot.arm_slice(arm)])
                assert q is not None
    # switched off, the same draws skip the check (and some palms are then out of reach)
    loose = OracleSampler(reach_check=False).sample(cloud, GRASP, SampleContext(
        step=0, last=False, rng=np.random.default_rng(3), surfaces=backend.surfaces(),
        surface_points=obs.surface_points, backend=backend), 30)
    unreachable = sum(robot.ik(a, p.T_o @ T, seed=home[robot.arm_slice(a)]) is None
                      for p in loose for a, T in p.T_pc.items())
    assert unreachable > 0


def test_the_carry_check_prefers_palms_the_arm_follows_through_the_turn(backend):
    from rpo_framework.motion.keyframes import object_frame_path
    from rpo_framework.registry import get_registry

    skill = get_registry().create("skill", "grasp_reorient")
    obs = backend.observe()
    cloud = CloudState(points=obs.object_points, points_ds=obs.object_points_ds, T_from_root=np.eye(4),
                       root_id=5, surface="table")

    def draw(n, **settings):
        c = SampleContext(step=0, last=False, rng=np.random.default_rng(4), surfaces=backend.surfaces(),
                          surface_points=obs.surface_points, backend=backend)
        sampler = OracleSampler(flip_prob=0.0, keep_prob=0.0, **settings)
        return sampler, sampler.sample(cloud, skill, c, n)

    sampler, out = draw(6, carry_check=4, carry_fallback=False)
    assert len(out) >= 3
    robot = backend.robot
    home = np.asarray(robot.home(), float)
    center = cloud.points.mean(axis=0)
    for p in out:
        carried = [(a, b) for _, a, b, moving in skill.object_keyframes(p.T_o, cloud, backend) if moving]
        assert len(carried) == 1
        Ks = object_frame_path(*carried[0], center, np.linspace(0.0, 1.0, 4))
        np.testing.assert_allclose(Ks[-1][:3, :3], p.T_o[:3, :3], atol=1e-9)  # the carry ends turned
        for arm, T in p.T_pc.items():
            sl = robot.arm_slice(arm)
            q_prev = robot.ik(arm, T, seed=home[sl])
            for K in Ks:  # the arm follows the palm through the turn without a branch switch
                q = robot.ik(arm, K @ T, seed=q_prev)
                assert q is not None and np.max(np.abs(q - q_prev)) <= sampler.settings["carry_jump"]
                q_prev = q
    # a bound no turn can meet: without the fallback every palm is rejected, and the reason counted
    strict, none = draw(2, carry_check=4, carry_jump=1e-6, carry_fallback=False, attempts=5)
    assert none == [] and strict.rejections["reach: the palm cannot follow the carry"] > 0
    # with it (the default) the check only orders the angles: the same draws as without a check
    _, fallback = draw(3, carry_check=4, carry_jump=1e-6)
    _, unchecked = draw(3, carry_check=0)
    assert len(fallback) == 3
    for a, b in zip(fallback, unchecked):
        for arm in ("left", "right"):
            np.testing.assert_allclose(a.T_pc[arm], b.T_pc[arm])


def test_a_flip_the_palms_cannot_make_is_proposed_as_another_turn():
    pts = box_cloud(size=(0.07, 0.08, 0.06), yaw=0.3)  # too low for a palm to clear a half turn
    sampler = OracleSampler(flip_prob=1.0, keep_prob=0.0, flip_fallback=False)
    assert sampler.sample(state(pts), GRASP, ctx(5), 3) == []
    sampler = OracleSampler(flip_prob=1.0, keep_prob=0.0)
    out = sampler.sample(state(pts), GRASP, ctx(5), 3)
    assert len(out) == 3 and {p.info["turn"] for p in out} == {"quarter"}
    assert sampler.rejections["flip: no contacts in any draw, another turn proposed"] == 3
    downs = [p.T_o[:3, :3].T @ [0, 0, -1.0] for p in out]
    assert all(abs(d[2]) < 0.05 for d in downs)  # a side face ends down
