"""The six palm skills in pybullet physics, FeasibleMotion's failure modes and the helpers.

Every physics test builds one cuboid (5-9 cm sides, task defaults: 0.2 kg, friction 0.5)
in front of the robot, lets the privileged ``oracle`` sampler propose parameters, checks
them with the skill's two-stage FeasibleMotion and executes the first feasible one: the
object must end within 3 cm and 20 degrees of the requested pose, moved only by frictional
contact with the palms.
"""

from __future__ import annotations

import numpy as np
import pytest

from rpo_framework.errors import RpoError
from rpo_framework.geometry import box_surface_points, make_transform, pose_error, rotation_about, se2_transform
from rpo_framework.interfaces import CloudState, FailureMode, SampleContext, SkillParams
from rpo_framework.registry import get_registry
from rpo_framework.robot import along_normal
from rpo_framework.scene import Surface
from rpo_framework.skills_base import (antipodal_angles, object_frame_path, planar_about, refine_contact, refine_onto_face,
                                       shift_carried)
from rpo_framework.task import parse_task

SKILLS = ["pull_right", "pull_left", "push_right", "push_left", "grasp_reorient", "pick_place"]


# ------------------------------------------------------------------------------ helpers


def _task(size, xy, yaw=0.0, rpy=(0, 0, 0)):
    return parse_task({
        "name": "skill-test",
        "object": {"shape": {"type": "cuboid", "size": list(size)},
                   "start": {"surface": "table", "xy": list(xy), "yaw_deg": yaw, "rpy_deg": list(rpy)}},
        "goal": {"relative": {"xyz": [0, 0, 0]}},
        "skeleton": ["pull_right"],
        "perception": {"width": 320, "height": 240},
    })


@pytest.fixture
def scene():
    """``scene(size, xy, yaw, rpy) -> (backend, cloud)``; backends are closed afterwards."""
    made = []

    def build(size, xy, yaw=0.0, rpy=(0, 0, 0)):
        backend = get_registry().create("backend", "pybullet")
        made.append(backend)
        backend.build_scene(_task(size, xy, yaw, rpy))
        obs = backend.observe()
        cloud = CloudState(points=obs.object_points, points_ds=obs.object_points_ds, T_from_root=np.eye(4),
                           root_id=len(made), surface="table")
        return backend, cloud

    yield build
    for b in made:
        b.close()


def _skill(name, **settings):
    return get_registry().create("skill", name, **settings)


def _first_feasible(skill, backend, cloud, seed, n=40):
    """The oracle's first proposal that passes FeasibleMotion (params, feasibility)."""
    sampler = get_registry().create("sampler", "oracle")
    ctx = SampleContext(step=0, last=False, rng=np.random.default_rng(seed), surfaces=backend.surfaces(),
                        backend=backend)
    for params in sampler.sample(cloud, skill, ctx, n):
        feas = skill.feasible(params, cloud, backend)
        if feas.ok:
            return params, feas
    pytest.fail(f"no feasible {skill.name} proposal among {n}")


def _frame(y_axis, z_hint):
    y = np.asarray(y_axis, float) / np.linalg.norm(y_axis)
    z = np.asarray(z_hint, float) - y * (y @ z_hint)
    z /= np.linalg.norm(z)
    return np.column_stack([np.cross(y, z), y, z])


# ----------------------------------------------------------------- skills in physics

# size (m), planar position, yaw (deg), which face is down, oracle seed
CASES = {
    "pull_right": ((0.06, 0.07, 0.05), (0.38, -0.06), 20.0, (0, 0, 0), 0),
    "pull_left": ((0.07, 0.06, 0.055), (0.38, 0.06), -15.0, (0, 0, 0), 0),
    "push_right": ((0.06, 0.065, 0.07), (0.37, -0.04), 10.0, (0, 0, 0), 1),
    "push_left": ((0.06, 0.065, 0.07), (0.37, 0.04), -10.0, (0, 0, 0), 1),
    "pick_place": ((0.06, 0.07, 0.065), (0.37, 0.0), 5.0, (0, 0, 0), 2),
    "grasp_reorient": ((0.09, 0.08, 0.08), (0.38, 0.02), -10.0, (0, 0, 0), 1),
}


@pytest.mark.parametrize("name", SKILLS)
def test_skill_moves_the_object_by_the_requested_transform(scene, name):
    size, xy, yaw, rpy, seed = CASES[name]
    backend, cloud = scene(size, xy, yaw, rpy)
    skill = _skill(name)
    params, feas = _first_feasible(skill, backend, cloud, seed)
    assert feas.stage == 2 and feas.motion.segments[0].q is not None
    before = backend.object_pose()
    res = skill.execute(params, cloud, backend, feas)
    after = backend.object_pose()
    cm, deg = pose_error(after, params.T_o @ before)
    assert res.ok, res.reason
    assert cm <= 3.0 and deg <= 20.0
    assert res.error_cm == pytest.approx(cm) and res.error_deg == pytest.approx(deg)
    assert res.contact_kept
    np.testing.assert_allclose(res.achieved_T_o, after @ np.linalg.inv(before), atol=1e-9)
    # the object really moved (by contact), and the robot went back home
    assert pose_error(after, before)[0] > 1.0 or pose_error(after, before)[1] > 10.0
    np.testing.assert_allclose(backend.robot_configuration(), backend.robot.home(), atol=0.03)


def test_execute_without_feasibility_plans_against_the_world(scene):
    backend, cloud = scene(*CASES["pull_left"][:4])
    skill = _skill("pull_left")
    params, _ = _first_feasible(skill, backend, cloud, 0)
    res = skill.execute(params, cloud, backend, None)
    assert res.ok, res.reason


# --------------------------------------------------------------- FeasibleMotion failures


def _top_contact(backend, arm="right", heading_deg=90.0):
    P = backend.object_pose()
    h = np.radians(heading_deg)
    return make_transform(_frame([0, 0, 1], [np.cos(h), np.sin(h), 0]), P[:3, 3])


def test_contact_below_the_table_collides_at_the_start(scene):
    backend, cloud = scene((0.06, 0.07, 0.05), (0.38, -0.06), 20.0)
    skill = _skill("pull_right")
    T = _top_contact(backend)
    T[2, 3] = 0.1 - 0.02  # 2 cm under the table top, palm facing down
    f = skill.feasible(SkillParams(T_o=np.eye(4), T_pc={"right": T}), cloud, backend)
    assert not f.ok and f.mode == FailureMode.COLLIDING_START and f.stage == 1
    assert "table" in f.reason


def test_target_out_of_reach_is_an_infeasible_path(scene):
    backend, cloud = scene((0.06, 0.07, 0.05), (0.38, -0.06), 20.0)
    skill = _skill("pull_right")
    params, _ = _first_feasible(skill, backend, cloud, 0)
    far = SkillParams(T_o=se2_transform(0.9, 0.0, 0.0), T_pc=params.T_pc)  # 90 cm further out
    f = skill.feasible(far, cloud, backend)
    assert not f.ok and f.mode == FailureMode.INFEASIBLE_PATH and "out of reach" in f.reason


def test_palm_that_would_hit_the_table_is_rejected(scene):
    backend, cloud = scene((0.06, 0.065, 0.07), (0.37, -0.04), 10.0)
    skill = _skill("push_right")
    P = backend.object_pose()
    n = -P[:3, 0]  # the face towards the robot
    p = P[:3, 3] + 0.03 * n
    p[2] = 0.1 + 0.01  # 1 cm above the table: the pad's lower edge is 2.5 cm below its centre
    T = make_transform(_frame(n, [0, 0, -1]), p)
    f = skill.feasible(SkillParams(T_o=se2_transform(0.05, 0.0, 0.0), T_pc={"right": T}), cloud, backend)
    assert not f.ok and f.mode == FailureMode.COLLIDING_START
    assert "palm_right" in f.reason and "table" in f.reason


def test_missing_or_bad_contacts_are_refused(scene):
    backend, cloud = scene((0.06, 0.07, 0.05), (0.38, -0.06), 20.0)
    f = _skill("grasp_reorient").feasible(SkillParams(T_o=np.eye(4), T_pc={"left": np.eye(4)}), cloud, backend)
    assert not f.ok and "right" in f.reason
    tilted = SkillParams(T_o=make_transform(rotation_about([1, 0, 0], 0.5)), T_pc={"right": _top_contact(backend)})
    f = _skill("pull_right").feasible(tilted, cloud, backend)
    assert not f.ok and f.mode == FailureMode.INFEASIBLE_PATH and "not planar" in f.reason
    # the same refusal without the robot, as the planner asks it of nodes one step from the end
    assert "not planar" in _skill("pull_right").refuse_subgoal(tilted.T_o, cloud)
    assert _skill("pull_right").refuse_subgoal(se2_transform(0.05, 0.0, 2.5), cloud) is None
    assert _skill("grasp_reorient").refuse_subgoal(tilted.T_o, cloud) is None


def test_antipodal_angles():
    L = make_transform(_frame([0, 1, 0], [0, 0, -1]), [0.4, 0.04, 0.15])
    R = make_transform(_frame([0, -1, 0], [0, 0, -1]), [0.4, -0.04, 0.15])
    assert antipodal_angles(L, R) == pytest.approx((0.0, 0.0), abs=1e-6)
    turned = make_transform(rotation_about([0, 0, 1], np.radians(20)) @ R[:3, :3], R[:3, 3])
    normals, line = antipodal_angles(L, turned)
    assert normals == pytest.approx(20.0, abs=1e-6) and line == pytest.approx(20.0, abs=1e-6)
    slid = make_transform(R[:3, :3], R[:3, 3] + [0.08 * np.tan(np.radians(30)), 0, 0])  # 30 deg off the line
    assert antipodal_angles(L, slid) == pytest.approx((0.0, 30.0), abs=1e-6)


def test_two_palms_that_do_not_squeeze_antipodally_are_rejected(scene):
    backend, cloud = scene((0.06, 0.08, 0.065), (0.37, 0.0), 0.0)
    c = cloud.points.mean(axis=0)
    L = make_transform(_frame([0, 1, 0], [0, 0, -1]), c + [0, 0.04, 0])
    R = make_transform(_frame([0, -1, 0], [0, 0, -1]), c - [0, 0.04, 0])
    slid = make_transform(R[:3, :3], R[:3, 3] + [0.025, 0, 0])  # 17 deg off the line through the centres
    params = SkillParams(T_o=make_transform(p=[0, 0, 0.0]), T_pc={"left": L, "right": slid})
    f = _skill("pick_place", antipodal_max_deg=10).feasible(params, cloud, backend)
    assert not f.ok and f.mode == FailureMode.INFEASIBLE_PATH and "not antipodal" in f.reason
    assert "antipodal" not in _skill("pick_place").feasible(params, cloud, backend).reason  # off by default
    ok = _skill("pick_place", antipodal_max_deg=10).contact_poses(SkillParams(T_o=np.eye(4), T_pc={"left": L, "right": R}), cloud)
    assert isinstance(ok, dict) and set(ok) == {"left", "right"}


def test_feasibility_leaves_the_world_exactly_as_it_was(scene):
    backend, cloud = scene((0.085, 0.08, 0.09), (0.38, 0.0), 0.0)
    pose, q = backend.object_pose(), backend.robot_configuration()
    sampler = get_registry().create("sampler", "oracle")
    ctx = SampleContext(step=0, last=False, rng=np.random.default_rng(0), surfaces=backend.surfaces(), backend=backend)
    modes = set()
    for name in ("pull_right", "grasp_reorient", "pick_place"):
        skill = _skill(name)
        for params in sampler.sample(cloud, skill, ctx, 6):
            f = skill.feasible(params, cloud, backend)
            modes.add(f.mode)
    assert len(modes) >= 2  # both feasible and infeasible checks ran
    assert np.array_equal(backend.object_pose(), pose)
    assert np.array_equal(backend.robot_configuration(), q)


# ------------------------------------------------------------------ oracle and settings


def test_oracle_contacts_follow_the_skill_conventions(scene):
    backend, cloud = scene((0.06, 0.07, 0.05), (0.38, -0.06), 20.0)
    sampler = get_registry().create("sampler", "oracle")
    ctx = SampleContext(step=0, last=False, rng=np.random.default_rng(0), surfaces=backend.surfaces(), backend=backend)
    top = 0.15
    for p in sampler.sample(cloud, _skill("pull_right"), ctx, 5):
        T = p.T_pc["right"]
        np.testing.assert_allclose(T[:3, 1], [0, 0, 1], atol=1e-3)  # pad faces down onto the (true) top face
        assert T[2, 3] == pytest.approx(top, abs=1e-3)
        assert abs(p.T_o[2, 2] - 1.0) < 1e-9 and p.target_surface == "table" and p.mask.shape == (100,)
    for p in sampler.sample(cloud, _skill("push_left"), ctx, 5):
        T = p.T_pc["left"]
        assert abs(T[2, 1]) < 1e-6 and T[2, 2] < -0.9  # side face (normal made horizontal), front down
        move = (p.T_o[:3, :3] @ cloud.points.mean(0) + p.T_o[:3, 3] - cloud.points.mean(0))[:2]
        assert move @ -T[:2, 1] > 0  # pushes away from the palm
    for p in sampler.sample(cloud, _skill("pick_place"), ctx, 5):
        L, R = p.T_pc["left"], p.T_pc["right"]
        np.testing.assert_allclose(L[:3, 1], -R[:3, 1], atol=1e-9)  # palms face each other
        assert L[1, 3] > R[1, 3] and L[2, 2] < 0 and R[2, 2] < 0


def test_unknown_settings_are_user_errors():
    with pytest.raises(RpoError, match="skill 'pull_right': invalid settings\n  - press: unknown setting"):
        _skill("pull_right", press=0.01)
    with pytest.raises(RpoError, match="lift_height: Input should be a valid number"):
        _skill("pick_place", lift_height="high")
    with pytest.raises(RpoError, match="sampler 'oracle': invalid settings\n  - nope: unknown setting"):
        get_registry().create("sampler", "oracle", nope=1)
    with pytest.raises(RpoError, match="margins: unknown setting.*\n  - known settings: margin"):
        get_registry().create("precondition", "on_surface", margins=0.1)
    s = _skill("pick_place", lift_height=0.08)
    assert s.settings["lift_height"] == 0.08 and s.subgoal_space == "SE3" and s.arms == ("left", "right")


def test_skill_declarations():
    reg = get_registry()
    for name in SKILLS:
        cls = reg.get("skill", name)
        assert cls.name == name and cls.subgoal_space in ("SE2", "SE3")
    assert reg.get("skill", "pull_right").default_preconditions == ["on_surface"]
    assert reg.get("skill", "grasp_reorient").default_preconditions == ["reorient_region"]
    assert reg.get("skill", "push_left").arms == ("left",)


# -------------------------------------------------------------------------- geometry


def _cloud(points):
    return CloudState(points=points, points_ds=points[:100], T_from_root=np.eye(4), root_id=99, surface="table")


def test_contact_refinement_moves_along_the_normal_only():
    T_box = make_transform(p=[0.4, 0.0, 0.125])
    cloud = _cloud(box_surface_points(T_box, np.array([0.06, 0.06, 0.05]), 0.002))
    T = make_transform(_frame([0, 0, 1], [1, 0, 0]), [0.401, 0.0005, 0.165])  # 1.5 cm above the top face
    R = refine_contact(T, cloud)
    assert R[2, 3] == pytest.approx(0.15, abs=1e-9)
    assert np.linalg.norm(R[:2, 3] - T[:2, 3]) < 0.002 and np.array_equal(R[:3, :3], T[:3, :3])
    away = make_transform(_frame([0, 0, 1], [1, 0, 0]), [0.6, 0.0, 0.165])  # nothing along this line
    assert np.array_equal(refine_contact(away, cloud), away)
    # a moved node cloud (cached tree of its root) gives the moved answer
    M = se2_transform(0.05, 0.02, 0.3)
    moved = cloud.transformed(M)
    np.testing.assert_allclose(refine_contact(M @ T, moved)[:3, 3], (M @ R)[:3, 3], atol=0.003)  # grid ties


def test_contact_refinement_takes_the_surface_depth_of_a_noisy_cloud():
    """With depth noise the cloud point nearest the normal line is off the face by the noise;
    the median depth of its neighbours is on it. On a noise-free face both rules agree."""
    T_box = make_transform(p=[0.4, 0.0, 0.125])
    clean = box_surface_points(T_box, np.array([0.06, 0.06, 0.05]), 0.002)
    T = make_transform(_frame([0, 0, 1], [1, 0, 0]), [0.401, 0.0005, 0.165])
    np.testing.assert_array_equal(refine_contact(T, _cloud(clean), surface_radius=0.01),
                                  refine_contact(T, _cloud(clean)))
    rng = np.random.default_rng(0)
    errors = {0.0: [], 0.01: []}
    for k in range(20):
        noisy = clean + rng.normal(0.0, 0.003, clean.shape)
        cloud = CloudState(points=noisy, points_ds=noisy[:100], T_from_root=np.eye(4), root_id=200 + k, surface="table")
        for r in errors:
            errors[r].append(abs(refine_contact(T, cloud, surface_radius=r)[2, 3] - 0.15))
    assert np.mean(errors[0.01]) < 0.001 < np.mean(errors[0.0])


def test_contact_refinement_depth_is_unbiased_on_a_noisy_face():
    """The median depth of a noisy face is taken over a cylinder about the normal line, not a
    ball about the found point (which leans to that point's depth): unbiased, and well under
    the noise; a noise-free face gives the face's own depth."""
    T_box = make_transform(p=[0.4, 0.0, 0.125])
    clean = box_surface_points(T_box, np.array([0.06, 0.06, 0.05]), 0.004)
    T = make_transform(_frame([0, 0, 1], [1, 0, 0]), [0.401, 0.0005, 0.165])
    assert refine_contact(T, _cloud(clean), surface_radius=0.01)[2, 3] == pytest.approx(0.15)
    rng = np.random.default_rng(1)
    depth = []
    for k in range(60):
        noisy = clean + rng.normal(0.0, 0.003, clean.shape)
        cloud = CloudState(points=noisy, points_ds=noisy[:100], T_from_root=np.eye(4), root_id=400 + k, surface="table")
        depth.append(refine_contact(T, cloud, surface_radius=0.01)[2, 3] - 0.15)
    assert abs(np.mean(depth)) < 0.0004 and np.std(depth) < 0.001


def test_contact_refinement_onto_the_face_the_palm_faces():
    """A palm meant for the +x side of a noisy box, 6 mm below its top edge: the cloud point
    nearest its normal line can be a noisy point of the top face, centimetres inside the
    side; refinement onto the face the palm faces puts it on the side, at the side's depth.
    On a clean face it gives the face's depth; a cloud without planar faces (a sphere)
    has no face to refine onto."""
    T_box = make_transform(p=[0.4, 0.0, 0.125])
    size = np.array([0.08, 0.07, 0.06])
    rng = np.random.default_rng(2)
    clean = box_surface_points(T_box, size, 0.004)
    clean = clean[clean[:, 2] > 0.125 - 0.03 + 1e-6]  # the cameras never see the bottom
    T = make_transform(_frame([1, 0, 0], [0, 0, 1]), [0.43, 0.01, 0.155 - 0.006])  # 1 cm inside the +x face
    on = refine_onto_face(T, _cloud(clean))
    assert on[0, 3] == pytest.approx(0.44, abs=1e-9) and np.array_equal(on[1:3, 3], T[1:3, 3])
    assert np.array_equal(on[:3, :3], T[:3, :3])
    nearest, face = [], []
    for k in range(20):
        noisy = clean + rng.normal(0.0, 0.0025, clean.shape)
        cloud = CloudState(points=noisy, points_ds=noisy[:100], T_from_root=np.eye(4), root_id=600 + k, surface="table")
        nearest.append(refine_contact(T, cloud, surface_radius=0.01)[0, 3] - 0.44)
        face.append(refine_onto_face(T, cloud)[0, 3] - 0.44)
    assert np.max(np.abs(face)) < 0.002 and abs(np.mean(face)) < 0.0007
    assert np.max(np.abs(nearest)) > 0.01  # the nearest-point rule lands inside the side at times
    S = rng.normal(size=(1500, 3))
    S = 0.05 * S / np.linalg.norm(S, axis=1, keepdims=True) + [0.4, 0.0, 0.15]
    assert refine_onto_face(T, _cloud(S)) is None


def test_contact_refinement_takes_the_first_surface_the_palm_meets():
    """The palm of the test above, refined with ``first_hit``: of the cloud points near its
    normal line it takes the least deep one, the side it meets first, never the top face's
    points centimetres further in; on a clean face both rules find the face."""
    T_box = make_transform(p=[0.4, 0.0, 0.125])
    size = np.array([0.08, 0.07, 0.06])
    rng = np.random.default_rng(2)
    clean = box_surface_points(T_box, size, 0.004)
    clean = clean[clean[:, 2] > 0.125 - 0.03 + 1e-6]
    T = make_transform(_frame([1, 0, 0], [0, 0, 1]), [0.43, 0.01, 0.155 - 0.006])
    assert refine_contact(T, _cloud(clean), first_hit=0.004)[0, 3] == pytest.approx(0.44, abs=1e-9)
    first, nearest = [], []
    for k in range(20):
        noisy = clean + rng.normal(0.0, 0.0025, clean.shape)
        cloud = CloudState(points=noisy, points_ds=noisy[:100], T_from_root=np.eye(4), root_id=700 + k, surface="table")
        first.append(refine_contact(T, cloud, surface_radius=0.01, first_hit=0.004)[0, 3] - 0.44)
        nearest.append(refine_contact(T, cloud, surface_radius=0.01)[0, 3] - 0.44)
    assert np.max(np.abs(first)) < 0.004 and np.max(np.abs(nearest)) > 0.01


def test_interpolation_about_the_object():
    c = np.array([0.4, 0.1, 0.13])
    T_o = make_transform(rotation_about([0, 0, 1], 0.8), [0.05, -0.02, 0.0]) @ make_transform(p=-c) @ \
        make_transform(p=c)
    path = object_frame_path(np.eye(4), T_o, c, np.linspace(0, 1, 5))
    np.testing.assert_allclose(path[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(path[-1], T_o, atol=1e-12)
    centres = path[:, :3, :3] @ c + path[:, :3, 3]
    np.testing.assert_allclose(np.diff(centres, axis=0), np.diff(centres, axis=0)[:1].repeat(4, 0), atol=1e-12)
    tilt = make_transform(rotation_about([1, 0, 0], 0.02)) @ T_o
    P = planar_about(tilt, c)
    assert P[2, 2] == pytest.approx(1.0) and (P[:3, :3] @ c + P[:3, 3])[2] == pytest.approx(c[2])
    T = make_transform(_frame([0, 1, 0], [0, 0, -1]), [0.3, 0.0, 0.2])
    np.testing.assert_allclose(along_normal(T, 0.05)[:3, 3], [0.3, 0.05, 0.2])


def test_a_shifted_carry_is_a_detour_and_the_lift_and_place_stay_as_they_were():
    L, A = make_transform(p=[0, 0, 0.08]), make_transform(rotation_about([0, 1, 0], np.pi / 2), [0.02, 0, 0.1])
    T_o = make_transform(A[:3, :3], [0.02, 0, 0.01])
    keys = [("lift", np.eye(4), L, False), ("carry", L, A, True), ("place", A, T_o, False)]
    out = shift_carried(keys, (0.0, -0.06, 0.02))
    D = make_transform(p=[0.0, -0.06, 0.02])
    assert [k[0] for k in out] == ["lift", "carry_out", "carry", "carry_back", "place"]
    assert [k[3] for k in out] == [False, True, True, True, False]
    want = [np.eye(4), L, L, D @ L, D @ L, D @ A, D @ A, A, A, T_o]  # lift and place as they were
    for got, w in zip([K for k in out for K in k[1:3]], want):
        np.testing.assert_allclose(got, w, atol=1e-12)
    planar = [("manipulate", np.eye(4), T_o, False)]  # nothing carried: nothing moves
    np.testing.assert_allclose(shift_carried(planar, (0.1, 0.1, 0.1))[0][2], T_o)


def test_a_grasp_reorient_feasible_only_with_its_carry_shifted_executes_it(scene):
    """Of the oracle's proposals, one that the straight carry cannot do but a shifted carry
    can: FeasibleMotion returns the shifted motion, execution follows it and the object
    reaches the subgoal; with no shifts to try, the rejection is the straight carry's."""
    size, xy, yaw, rpy, _ = CASES["grasp_reorient"]
    backend, cloud = scene(size, xy, yaw, rpy)
    shifts = [(0.0, 0.0, 0.0), (0.0, 0.10, 0.0), (0.0, -0.10, 0.0), (0.0, 0.0, 0.08)]
    skill, straight = _skill("grasp_reorient", carry_offsets=shifts), _skill("grasp_reorient")
    assert straight.carry_shifts() == [(0.0, 0.0, 0.0)]  # the default: the straight carry only
    sampler = get_registry().create("sampler", "oracle")
    for seed in range(6):
        ctx = SampleContext(step=0, last=False, rng=np.random.default_rng(seed), surfaces=backend.surfaces(),
                            backend=backend)
        for params in sampler.sample(cloud, skill, ctx, 20):
            alone = straight.feasible(params, cloud, backend)
            if alone.ok:
                continue
            feas = skill.feasible(params, cloud, backend)
            if feas.ok:
                break
        else:
            continue
        break
    else:
        pytest.fail("no proposal is feasible only with a shifted carry")
    carry = next(sg for sg in feas.motion.segments if sg.label == "carry")
    unshifted = straight.plan_motion(params, cloud, backend)
    straight_carry = next(sg for sg in unshifted.segments if sg.label == "carry")
    moved = carry.object_poses[0][:3, 3] - straight_carry.object_poses[0][:3, 3]
    assert any(np.allclose(moved, d, atol=1e-9) for d in skill.carry_shifts()[1:])
    np.testing.assert_allclose(feas.motion.info["carry_shift"], moved, atol=1e-9)  # the motion says which
    assert unshifted.info["carry_shift"] is None
    for label in ("lift", "place"):  # the object leaves and meets its support as without the shift
        np.testing.assert_allclose(next(sg for sg in feas.motion.segments if sg.label == label).object_poses,
                                   next(sg for sg in unshifted.segments if sg.label == label).object_poses, atol=1e-9)
    assert alone.mode == FailureMode.INFEASIBLE_PATH and alone.reason
    start = backend.object_pose()
    res = skill.execute(params, cloud, backend, feas)
    assert res.ok and res.contact_kept, res.reason
    assert res.info["carry_shift"] == feas.motion.info["carry_shift"]
    e_cm, e_deg = pose_error(backend.object_pose(), params.T_o @ start)
    assert e_cm < 3.0 and e_deg < 20.0


# ----------------------------------------------------------------------- preconditions


def test_preconditions():
    reg = get_registry()
    table = Surface(name="table", kind="table")
    ctx = SampleContext(step=0, last=False, rng=np.random.default_rng(0), surfaces={"table": table})
    on = _cloud(box_surface_points(make_transform(p=[0.4, 0.0, 0.125]), np.array([0.06, 0.06, 0.05]), 0.005))
    off = on.transformed(se2_transform(0.5, 0.0, 0.0))  # x = 0.9: past the table's far edge
    assert reg.create("precondition", "on_surface").check(on, ctx).ok
    r = reg.create("precondition", "on_surface").check(off, ctx)
    assert not r.ok and "table" in r.reason
    unknown = CloudState(on.points, on.points_ds, np.eye(4), surface="shelf")
    assert not reg.create("precondition", "on_surface").check(unknown, ctx).ok
    region = reg.create("precondition", "reorient_region")
    assert region.check(on, ctx).ok
    assert not region.check(on.transformed(se2_transform(0.0, 0.3, 0.0)), ctx).ok
    custom = reg.create("precondition", "reorient_region", x_range=[0.45, 0.5], y_range=[-0.1, 0.1])
    assert not custom.check(on, ctx).ok
    with pytest.raises(RpoError, match="x_range: must have low < high"):
        reg.create("precondition", "reorient_region", x_range=[0.5, 0.4])
    with pytest.raises(RpoError, match="y_range: must be two numbers"):
        reg.create("precondition", "reorient_region", y_range=[0.1])


# ----------------------------------------------------------------- guarded press


def test_the_guarded_press_moves_a_palm_along_its_normal_only(scene):
    from rpo_framework.grip import GuardedPress

    backend, _ = scene(*CASES["grasp_reorient"][:4])
    robot = backend.robot
    guard = GuardedPress(backend, robot, ("left", "right"), _skill("grasp_reorient", guarded_press=True).settings)
    q = np.asarray(robot.home(), float)
    moved = guard.shift(q, {"left": 0.002, "right": -0.001})
    for arm, d in (("left", 0.002), ("right", -0.001)):
        sl = robot.arm_slice(arm)
        T0, T1 = robot.fk(arm, q[sl]), robot.fk(arm, moved[sl])
        np.testing.assert_allclose(T1[:3, 3], along_normal(T0, -d)[:3, 3], atol=2e-5)
        assert pose_error(T1, T0)[1] < 0.01


@pytest.mark.parametrize("error_mm", [-2.0, 2.0])
def test_the_guarded_press_finds_the_faces_of_contacts_proposed_off_them(scene, error_mm):
    """Contacts proposed 2 mm inside the faces (-) or in front of them (+), unrefined: the
    palms find each face by touch, press the planned depth from there, and the
    grasp-reorient succeeds; the offset they report is the proposal's error."""
    size, xy, yaw, rpy, seed = CASES["grasp_reorient"]
    backend, cloud = scene(size, xy, yaw, rpy)
    skill = _skill("grasp_reorient", guarded_press=True, refine_contacts=False)
    params, _ = _first_feasible(skill, backend, cloud, seed)
    params = SkillParams(T_o=params.T_o, T_pc={a: along_normal(T, error_mm / 1000) for a, T in params.T_pc.items()},
                         target_surface=params.target_surface)
    feas = skill.feasible(params, cloud, backend)
    assert feas.ok, feas.reason
    before = backend.object_pose()
    res = skill.execute(params, cloud, backend, feas)
    g = res.info["guarded_press"]
    assert set(g["touch_N"]) == {"left", "right"} and min(g["touch_N"].values()) >= 0.3
    # the two palms meet the object together: their mean offset is the proposal's error
    assert np.mean(list(g["offset_mm"].values())) == pytest.approx(error_mm, abs=0.6), g
    cm, deg = pose_error(backend.object_pose(), params.T_o @ before)
    assert res.ok and res.contact_kept and cm <= 3.0 and deg <= 20.0, res.reason
