"""The heuristic sampler on synthetic clouds (no simulator needed)."""

import numpy as np
import pytest

from rpo_framework.geometry import box_surface_points, make_transform, rotation_about, transform_points
from rpo_framework.interfaces import CloudState, SampleContext
from rpo_framework.scene import Surface
from rpo_plugins.samplers.heuristic import HeuristicSampler


class FakeSkill:
    def __init__(self, name, arms, space):
        self.name, self.arms, self.subgoal_space = name, arms, space


def table_cloud():
    g = np.linspace(-0.3, 0.3, 61)
    xy = np.array(np.meshgrid(g + 0.4, g)).reshape(2, -1).T
    return np.column_stack([xy, np.full(len(xy), 0.1)])


def box_cloud(size=(0.06, 0.08, 0.05), center=(0.4, -0.05), yaw=0.4):
    T = make_transform(rotation_about([0, 0, 1], yaw), [center[0], center[1], 0.1 + size[2] / 2])
    return box_surface_points(T, np.asarray(size), spacing=0.004)


def ctx(seed=0, **kw):
    table = Surface(name="table", kind="table")
    return SampleContext(step=0, last=False, rng=np.random.default_rng(seed), surfaces={"table": table},
                         surface_points={"table": table_cloud()}, **kw)


def state(pts):
    return CloudState(points=pts, points_ds=pts[:100], T_from_root=np.eye(4), root_id=1, surface="table")


def test_pull_contacts_on_top_facing_down_and_subgoal_planar():
    pts = box_cloud()
    out = HeuristicSampler().sample(state(pts), FakeSkill("pull_right", ("right",), "SE2"), ctx(), 10)
    assert len(out) == 10
    top = pts[:, 2].max()
    for p in out:
        T = p.T_pc["right"]
        assert T[2, 3] == pytest.approx(top, abs=0.003)
        np.testing.assert_allclose(T[:3, 1], [0, 0, 1], atol=1e-9)  # pad normal (-y) points down
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
        assert p.T_o[2, 3] == pytest.approx(0) and p.T_o[2, 2] == pytest.approx(1)
        c = transform_points(p.T_o, pts).mean(0)
        assert Surface(name="table", kind="table").contains_xy(c[:2], margin=0.05)


def test_push_moves_away_from_palm():
    pts = box_cloud()
    for p in HeuristicSampler().sample(state(pts), FakeSkill("push_right", ("right",), "SE2"), ctx(1), 10):
        n = p.T_pc["right"][:3, 1]
        assert abs(n[2]) < 0.35
        move = transform_points(p.T_o, pts).mean(0) - pts.mean(0)
        assert move[:2] @ -n[:2] > 0


def test_grasp_reorient_antipodal_and_registered_on_table():
    pts = box_cloud()
    sampler = HeuristicSampler()
    out = sampler.sample(state(pts), FakeSkill("grasp_reorient", ("left", "right"), "SE3"), ctx(2), 8)
    assert len(out) >= 6
    for p in out:
        L, R = p.T_pc["left"], p.T_pc["right"]
        assert L[:3, 1] @ R[:3, 1] < -0.95  # palms face each other
        assert L[1, 1] >= -1e-9  # the left palm touches the +y side
        assert L[:3, 2][2] < 0 and R[:3, 2][2] < 0  # palm fronts point down
        moved = transform_points(p.T_o, pts)
        assert moved[:, 2].min() == pytest.approx(0.1, abs=0.004)  # rests on the table
        np.testing.assert_allclose(np.linalg.det(p.T_o[:3, :3]), 1.0, atol=1e-6)


def test_final_step_contacts_avoid_the_face_that_ends_down():
    pts = box_cloud(yaw=0.0)
    flip = make_transform(rotation_about([1, 0, 0], np.pi / 2))
    c = pts.mean(0)
    T_fixed = make_transform(p=c + [0, 0, 0.005]) @ flip @ make_transform(p=-c)
    out = HeuristicSampler().sample(state(pts), FakeSkill("grasp_reorient", ("left", "right"), "SE3"),
                                    ctx(3, fixed_subgoal=T_fixed), 6)
    assert out
    for p in out:
        # the +/-y faces become bottom/top, so contacts are on the +/-x faces
        assert abs(p.T_pc["left"][0, 1]) > 0.95


def test_cylinder_uses_bounding_box():
    import trimesh

    m = trimesh.creation.cylinder(radius=0.03, height=0.1)
    pts = np.asarray(m.sample(3000, seed=0)) + [0.4, 0.0, 0.15]
    out = HeuristicSampler().sample(state(pts), FakeSkill("grasp_reorient", ("left", "right"), "SE3"), ctx(4), 5)
    assert out


def test_unknown_setting_is_an_error():
    from rpo_framework.errors import RpoError

    with pytest.raises(RpoError, match="max_translaton: unknown setting"):
        HeuristicSampler(max_translaton=1)


def test_two_palm_planar_skill_gets_antipodal_side_contacts_and_planar_subgoal():
    pts = box_cloud()
    out = HeuristicSampler().sample(state(pts), FakeSkill("lift_turn", ("left", "right"), "SE2"), ctx(5), 6)
    assert out
    for p in out:
        L, R = p.T_pc["left"], p.T_pc["right"]
        assert L[:3, 1] @ R[:3, 1] < -0.95 and abs(L[2, 1]) < 0.2  # side faces, facing each other
        np.testing.assert_allclose(p.T_o[2, :3], [0, 0, 1], atol=1e-9)
        assert p.T_o[2, 3] == pytest.approx(0)


def seen_cloud(size, **kw):
    """A box cloud as the corner cameras see it: the face on the table is missing."""
    pts = box_cloud(size=size, **kw)
    return pts[pts[:, 2] > pts[:, 2].min() + 0.001]


def face_put_down(T_o):
    """The body-fixed direction (world frame at the start) that ``T_o`` turns to face down."""
    return T_o[:3, :3].T @ np.array([0.0, 0.0, -1.0])


def test_a_quarter_turn_puts_a_side_face_down_and_every_side_is_proposed():
    """The resting face is unseen: no side plane may be mistaken for it (which left one side
    face out), and the top face, opposite the resting one, is never a 90 degree turn."""
    skill = FakeSkill("grasp_reorient", ("left", "right"), "SE3")
    pts = seen_cloud((0.06, 0.08, 0.05))
    out = HeuristicSampler().sample(state(pts), skill, ctx(3), 80)
    assert len(out) >= 60
    downs = set()
    for p in out:
        d = face_put_down(p.T_o)
        if p.info["turn_deg"] == 90:
            assert abs(d[2]) < 0.2, "a 90 degree turn must put a side face down"
            downs.add(tuple(np.round(d[:2], 1)))
        assert d[2] < 0.8, "the top face is put down only by a flip"
    assert len(downs) == 4  # each of the four side faces


def test_a_turn_may_keep_the_face_that_is_down():
    """A lift and re-place: what a later step needs when a symmetric object's goal asks for the
    opposite face (its flip-equivalent pose keeps the face down, turned about the vertical)."""
    skill = FakeSkill("grasp_reorient", ("left", "right"), "SE3")
    pts = seen_cloud((0.06, 0.08, 0.07))
    out = HeuristicSampler(keep_weight=100.0).sample(state(pts), skill, ctx(7), 12)
    keeps = [p for p in out if p.info["turn_deg"] == 0]
    assert len(keeps) >= 10
    for p in keeps:
        np.testing.assert_allclose(face_put_down(p.T_o), [0, 0, -1], atol=0.05)
        assert abs(p.T_o[2, 3]) < 0.01  # the bottom stays on the table
        for T in p.T_pc.values():
            assert abs(T[2, 1]) < 0.2  # palms on side faces, not the top
    none = HeuristicSampler(keep_weight=0.0).sample(state(pts), skill, ctx(7), 20)
    assert none and all(p.info["turn_deg"] != 0 for p in none)
    pick = HeuristicSampler(keep_weight=100.0).sample(state(pts), FakeSkill("pick_place", ("left", "right"), "SE3"), ctx(7), 5)
    assert all(p.info["turn_deg"] != 0 for p in pick)  # only grasp-reorient offers it


def test_a_flip_puts_the_top_face_down_about_the_grasp_axis():
    skill = FakeSkill("grasp_reorient", ("left", "right"), "SE3")
    pts = seen_cloud((0.06, 0.08, 0.095))  # tall enough for the 6.6 cm palm at both ends
    out = HeuristicSampler(flip_weight=100.0).sample(state(pts), skill, ctx(4), 10)
    flips = [p for p in out if p.info["turn_deg"] == 180]
    assert len(flips) >= 8
    for p in flips:
        np.testing.assert_allclose(face_put_down(p.T_o), [0, 0, 1], atol=0.05)
        axis = p.T_pc["left"][:3, 1]  # the palms' normal: the flip turns about it (then a yaw)
        assert abs(axis[2]) < 0.05 and abs((p.T_o[:3, :3] @ axis)[2]) < 0.05
        for T in p.T_pc.values():
            assert T[2, 3] > 0.1 and (p.T_o @ T)[2, 3] > 0.1
    # a 5 cm box cannot be flipped: the palm, 6.6 cm wide, would go into the table at one end
    low = HeuristicSampler(flip_weight=100.0).sample(state(seen_cloud((0.06, 0.08, 0.05))), skill, ctx(4), 10)
    assert all(p.info["turn_deg"] == 90 for p in low)


def test_palm_angles_cover_the_full_circle():
    skill = FakeSkill("grasp_reorient", ("left", "right"), "SE3")
    out = HeuristicSampler().sample(state(seen_cloud((0.07, 0.08, 0.09))), skill, ctx(5), 80)
    fronts = np.array([p.T_pc["left"][:3, 2] for p in out])
    # no cone about straight down (the old one kept fronts within 55 degrees of it); a front
    # pointing up is still impossible: the palm body behind the tip would go into the table
    assert (fronts[:, 2] > -0.3).any() and (fronts[:, 2] < -0.9).any()
    horizontal = fronts[np.abs(fronts[:, 2]) < 0.3]
    assert np.ptp(np.degrees(np.arctan2(horizontal[:, 1], horizontal[:, 0]))) > 90


def test_pull_targets_are_absolute_with_any_yaw():
    skill = FakeSkill("pull_right", ("right",), "SE2")
    out = HeuristicSampler().sample(state(box_cloud()), skill, ctx(6), 200)
    yaws = np.degrees([np.arctan2(p.T_o[1, 0], p.T_o[0, 0]) for p in out])
    assert yaws.min() < -150 and yaws.max() > 150
    pts = box_cloud()
    moved = np.array([transform_points(p.T_o, pts).mean(0)[:2] for p in out])
    assert np.linalg.norm(moved - pts.mean(0)[:2], axis=1).max() > 0.2  # beyond the old 15 cm
    assert moved[:, 0].min() >= 0.22 - 1e-9 and moved[:, 0].max() <= 0.55 + 1e-9


def test_an_unknown_pull_target_is_a_user_error():
    from rpo_framework.errors import RpoError

    with pytest.raises(RpoError, match="pull_target: Input should be 'absolute' or 'relative'"):
        HeuristicSampler(pull_target="absolut")
