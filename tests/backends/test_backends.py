"""Acceptance tests of the simulator backends, written against the Backend/Robot interfaces.

Every test runs for each name in ``BACKENDS`` (pybullet and SAPIEN; both come with the
test extra, and a missing simulator fails its tests). A backend is looked up in the
plugin registry (entry points), so these tests also check its registration. Only interface
methods are used, so another simulator's backend can be added to the list unchanged.
"""

from __future__ import annotations

import copy
import importlib
import importlib.util

import numpy as np
import pytest

from rpo_framework.errors import RpoError
from rpo_framework.geometry import invert, make_transform, pose_error, rotation_about, transform_points
from rpo_framework.interfaces import Backend, JointTrajectory, Robot
from rpo_framework.task import parse_task

BACKENDS = ["pybullet", "sapien"]
#: Where each backend's plugin module lives, installed (rpo_plugins) or in the source tree.
_MODULES = {"pybullet": ("rpo_plugins.backends.pybullet_backend", "plugins.backends.pybullet_backend"),
            "sapien": ("rpo_plugins.backends.sapien_backend", "plugins.backends.sapien_backend")}
#: Simulators a backend needs; its tests fail where the module is missing.
_SIMULATORS = {"pybullet": "pybullet", "sapien": "sapien"}


# ------------------------------------------------------------------------------ helpers


def task_dict(**overrides) -> dict:
    """A minimal valid task: a 6 x 8 x 5 cm box on the table in front of the right arm.

    Keyword arguments replace top-level keys (``surfaces``, ``object``, ``perception`` ...).
    """
    base = {
        "name": "backend_test",
        "surfaces": [{"name": "table", "kind": "table"}],
        "object": {"shape": {"type": "cuboid", "size": [0.06, 0.08, 0.05]},
                   "start": {"surface": "table", "xy": [0.42, -0.15], "yaw_deg": 0}},
        "goal": {"relative": {"xyz": [-0.1, 0.0, 0.0]}},
        "skeleton": ["pull_right"],
    }
    base.update(copy.deepcopy(overrides))
    return base


def palm_down(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """Tip pose with the gel pad facing down (tip +y = world +z), fingers at ``yaw``."""
    z_axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    y_axis = np.array([0.0, 0.0, 1.0])
    return make_transform(np.stack([np.cross(y_axis, z_axis), y_axis, z_axis], axis=1), [x, y, z])


def box_surface_distance(points: np.ndarray, T_box: np.ndarray, size) -> np.ndarray:
    """Unsigned distance of each point to the surface of a box (pose, full extents)."""
    local = transform_points(invert(T_box), points)
    q = np.abs(local) - np.asarray(size) / 2
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return np.abs(outside + inside)


def _backend_class(name: str) -> type:
    from rpo_framework.registry import get_registry

    registry = get_registry()
    if registry.has("backend", name):
        return registry.get("backend", name)
    for module_name in _MODULES[name]:  # entry points not loaded, or not pip-installed
        try:
            module = importlib.import_module(module_name)
        except ImportError:
            continue
        return next(c for c in module.rpo_register_backends() if c.name == name)
    raise ImportError(f"cannot find the {name} backend plugin ({', '.join(_MODULES[name])})")


@pytest.fixture(params=BACKENDS)
def backend_name(request) -> str:
    if importlib.util.find_spec(_SIMULATORS[request.param]) is None:
        pytest.fail(f"{_SIMULATORS[request.param]} is missing: the test extra installs every backend's simulator")
    return request.param


@pytest.fixture
def make_backend(backend_name):
    """Factory: ``make_backend(task_dict)`` builds the scene; all are closed afterwards."""
    made: list[Backend] = []

    def make(raw: dict | None = None) -> Backend:
        task = parse_task(raw or task_dict())
        backend = _backend_class(backend_name)(**task.backend_settings)
        backend.build_scene(task)
        made.append(backend)
        return backend

    yield make
    for b in made:
        b.close()


@pytest.fixture
def backend(make_backend) -> Backend:
    return make_backend()


def _world_state(b: Backend) -> tuple[np.ndarray, np.ndarray]:
    return b.object_pose().copy(), b.robot_configuration().copy()


# ----------------------------------------------------------------------- construction


def test_registered_and_is_a_backend(backend_name):
    cls = _backend_class(backend_name)
    assert issubclass(cls, Backend) and cls.name == backend_name


def test_unknown_setting_is_a_user_error(backend_name):
    with pytest.raises(RpoError, match="bogus"):
        _backend_class(backend_name)(bogus=1)


def test_scene_starts_settled_at_the_task_pose(backend):
    task = parse_task(task_dict())
    cm, deg = pose_error(backend.object_pose(), task.start_pose())
    assert cm < 0.3 and deg < 1.0
    robot = backend.robot
    assert isinstance(robot, Robot)
    np.testing.assert_allclose(backend.robot_configuration(), robot.home(), atol=1e-3)
    lo, hi = robot.joint_limits()
    assert lo.shape == hi.shape == (14,) and np.all(lo < hi)
    assert set(backend.surfaces()) == {"table"}


def test_two_backends_in_one_process_are_independent(make_backend):
    a = make_backend()
    b = make_backend(task_dict(object={"shape": {"type": "cylinder", "radius": 0.03, "height": 0.1},
                                       "start": {"surface": "table", "xy": [0.35, 0.1]}}))
    a.set_object_pose(make_transform(None, [0.3, 0.0, 0.3]))
    a.step(0.2)
    assert abs(b.object_pose()[0, 3] - 0.35) < 1e-3 and abs(b.object_pose()[2, 3] - 0.15) < 2e-3


def _l_shape(path) -> str:
    import trimesh

    bar = trimesh.creation.box(extents=[0.12, 0.04, 0.04])
    post = trimesh.creation.box(extents=[0.04, 0.04, 0.08])
    post.apply_translation([0.04, 0.0, 0.06])
    trimesh.util.concatenate([bar, post]).export(str(path))
    return str(path)


@pytest.mark.parametrize("shape", ["cylinder", "bottle", "mesh_convex", "mesh_decomposed"])
def test_object_shapes_rest_where_the_task_puts_them(make_backend, shape, tmp_path):
    shapes = {
        "cylinder": {"type": "cylinder", "radius": 0.03, "height": 0.1},
        "bottle": {"type": "bottle"},
        "mesh_convex": {"type": "mesh", "file": _l_shape(tmp_path / "l.obj"), "collision": "convex"},
        "mesh_decomposed": {"type": "mesh", "file": _l_shape(tmp_path / "l.obj"), "collision": "decomposed"},
    }
    raw = task_dict(object={"shape": shapes[shape], "start": {"surface": "table", "xy": [0.4, -0.1], "yaw_deg": 20}},
                    perception={"width": 320, "height": 240})
    backend = make_backend(raw)
    cm, deg = pose_error(backend.object_pose(), parse_task(raw).start_pose())
    assert cm < 0.3 and deg < 2.0
    backend.step(0.5)
    cm, deg = pose_error(backend.object_pose(), parse_task(raw).start_pose())
    assert cm < 0.3 and deg < 2.0, "the object does not rest stably"
    obs = backend.observe()
    assert len(obs.object_points) > 200 and obs.object_points[:, 2].min() > 0.099


# ---------------------------------------------------------------------------- kinematics


@pytest.mark.parametrize("arm", ["left", "right"])
def test_ik_round_trips_over_the_front_of_the_table(backend, arm):
    robot = backend.robot
    side = 1.0 if arm == "left" else -1.0
    poses = [palm_down(x, side * y, z) for x in np.linspace(0.25, 0.5, 5)
             for y in np.linspace(0.02, 0.35, 4) for z in (0.15, 0.22, 0.3)]
    assert len(poses) >= 50
    lo, hi = robot.joint_limits()
    sl = robot.arm_slice(arm)
    for T in poses:
        q = robot.ik(arm, T)
        assert q is not None, f"no IK for reachable pose at {T[:3, 3]}"
        assert np.all(q >= lo[sl] - 1e-9) and np.all(q <= hi[sl] + 1e-9)
        cm, deg = pose_error(robot.fk(arm, q), T)
        assert cm <= 0.2 and deg <= 2.0


@pytest.mark.parametrize("arm", ["left", "right"])
def test_ik_reports_unreachable_poses(backend, arm):
    robot = backend.robot
    for T in (make_transform(None, [1.5, 0.0, 0.3]), palm_down(0.0, 1.5, 0.2), make_transform(None, [0.4, 0.0, 1.6])):
        assert robot.ik(arm, T) is None


def test_seeded_ik_gives_a_continuous_cartesian_path(backend):
    robot = backend.robot
    q = robot.ik("right", palm_down(0.30, -0.2, 0.2, np.radians(60)))
    assert q is not None
    for k in range(1, 40):  # 4 mm steps
        q_next = robot.ik("right", palm_down(0.30 + 0.004 * k, -0.2, 0.2, np.radians(60)), q)
        assert q_next is not None and np.max(np.abs(q_next - q)) < 0.05
        q = q_next


# ---------------------------------------------------------------------------- collisions


def test_collision_queries(backend):
    robot = backend.robot
    assert not robot.in_collision(robot.home())
    q = robot.home()
    above = robot.ik("right", palm_down(0.30, -0.3, 0.15, np.radians(60)))
    q[7:] = robot.ik("right", palm_down(0.30, -0.3, 0.092, np.radians(60)), above)  # gel 8 mm into the table
    report = robot.in_collision(q)
    assert report.collides and ("palm_right", "table") in report.pairs
    assert ("palm_right", "table") not in robot.in_collision(q, allow=[("palm_right", "table")]).pairs
    q[7:] = above
    assert not robot.in_collision(q)


def test_palm_on_object_is_an_allowed_pair(backend):
    robot = backend.robot
    top = backend.object_pose()[:3, 3] + [0, 0, 0.025]
    q = robot.home()
    q[7:] = robot.ik("right", palm_down(*(top - [0, 0, 0.005]), np.radians(60)))
    report = robot.in_collision(q)
    assert ("object", "palm_right") in report.pairs
    assert not robot.in_collision(q, allow=[("palm_right", "object")])
    assert not robot.in_collision(q, check_object=False)


def test_queries_leave_the_world_unchanged(backend):
    backend.step(0.1)
    before = _world_state(backend)
    robot = backend.robot
    q = robot.home()
    q[7:] = robot.ik("right", palm_down(0.35, -0.15, 0.12))
    robot.fk("left", q[:7])
    robot.in_collision(q)
    robot.path_in_collision(np.stack([robot.home(), q]))
    robot.ik("left", make_transform(None, [1.5, 0, 0]))
    robot.plan_transit("right", robot.home(), q, timeout=1.0)
    after = _world_state(backend)
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_array_equal(before[1], after[1])


def test_ompl_plans_around_an_obstacle(make_backend):
    pillar = {"name": "pillar", "size": [0.06, 0.06, 0.2], "top": [0.38, -0.2, 0.3]}
    backend = make_backend(task_dict(surfaces=[{"name": "table", "kind": "table"}, pillar],
                                     object={"shape": {"type": "cuboid", "size": [0.05, 0.05, 0.05]},
                                             "start": {"surface": "table", "xy": [0.4, 0.25]}}))
    robot = backend.robot
    q_a, q_b = robot.home(), robot.home()
    q_a[7:] = robot.ik("right", palm_down(0.26, -0.2, 0.18, np.radians(60)))
    q_b[7:] = robot.ik("right", palm_down(0.50, -0.2, 0.18, np.radians(60)))
    assert not robot.in_collision(q_a) and not robot.in_collision(q_b)
    assert robot.path_in_collision(np.stack([q_a, q_b])).collides
    path = robot.plan_transit("right", q_a, q_b, timeout=5.0)
    assert path is not None and path.shape[1] == 14 and len(path) >= 3
    np.testing.assert_allclose(path[0], q_a)
    np.testing.assert_allclose(path[-1], q_b)
    np.testing.assert_allclose(path[:, :7], np.repeat(q_a[None, :7], len(path), axis=0))  # left arm still
    assert not robot.path_in_collision(path)


# ---------------------------------------------------------------------------- perception


def test_cuboid_cloud_lies_on_the_box(backend):
    obs = backend.observe()
    size = [0.06, 0.08, 0.05]
    assert len(obs.object_points) > 500
    d = box_surface_distance(obs.object_points, backend.object_pose(), size)
    assert d.max() <= 0.003, f"max distance to the box surface {d.max() * 1000:.2f} mm"
    assert obs.object_points_ds.shape == (100, 3)
    assert box_surface_distance(obs.object_points_ds, backend.object_pose(), size).max() <= 0.003
    # No table or robot points: all lie on the box (above), none beside its footprint.
    local = transform_points(invert(backend.object_pose()), obs.object_points)
    assert np.all(np.abs(local[:, :2]) <= np.array(size[:2]) / 2 + 0.003)
    assert all(n > 0 for n in obs.info["object_pixels"].values()), obs.info["object_pixels"]


def test_surfaces_give_separate_clouds(make_backend):
    shelf = {"name": "shelf", "size": [0.2, 0.3, 0.02], "top": [0.45, 0.25, 0.25]}
    backend = make_backend(task_dict(surfaces=[{"name": "table", "kind": "table"}, shelf]))
    obs = backend.observe()
    assert set(obs.surface_points) == {"table", "shelf"}
    table, shelf_pts = obs.surface_points["table"], obs.surface_points["shelf"]
    assert len(table) > 100 and len(shelf_pts) > 50
    T_table = make_transform(None, [0.11091, 0.0, 0.1 - 0.0191 / 2])
    assert box_surface_distance(table, T_table, [0.979, 1.0, 0.0191]).max() < 0.005
    # Mostly the top face (the rest: its visible edges). A 1 cm voxel grid has a cell boundary at
    # z = 0.1: depth round-off on either side of it doubles the top's cells in some renderers.
    assert np.mean(np.abs(table[:, 2] - 0.1) < 0.002) > 0.9
    T_shelf = make_transform(None, [0.45, 0.25, 0.24])
    assert box_surface_distance(shelf_pts, T_shelf, [0.2, 0.3, 0.02]).max() < 0.01
    assert obs.object_points[:, 2].min() > 0.1


def test_noisy_clouds_are_reproducible(make_backend):
    raw = task_dict(perception={"width": 320, "height": 240, "noise": {"enabled": True}})
    backend = make_backend(raw)
    backend.reset(7)
    a = backend.observe()
    backend.reset(7)
    b = backend.observe()
    np.testing.assert_array_equal(a.object_points, b.object_points)
    np.testing.assert_array_equal(a.object_points_ds, b.object_points_ds)
    np.testing.assert_array_equal(a.surface_points["table"], b.surface_points["table"])
    backend.reset(8)
    c = backend.observe()
    assert not np.array_equal(a.object_points_ds, c.object_points_ds)
    # Noise moves points off the surface, but only by millimetres.
    d = box_surface_distance(a.object_points, backend.object_pose(), [0.06, 0.08, 0.05])
    assert 0.0005 < np.median(d) < 0.005


def test_render_gives_an_rgb_image(backend):
    img = backend.render(160, 120)
    assert img is None or (img.shape == (120, 160, 3) and img.dtype == np.uint8 and img.std() > 1)


# ------------------------------------------------------------------------------- physics


def _pull_trajectory(backend: Backend, distance: float = 0.1) -> JointTrajectory:
    """Right palm down onto the box top (4 mm press), pull along -x, lift."""
    robot = backend.robot
    top = backend.object_pose()[:3, 3] + [0, 0, 0.025]
    x, y, z = top
    yaw = np.radians(60)
    waypoints = ([(x, y, zz) for zz in np.linspace(z + 0.08, z - 0.004, 25)]
                 + [(xx, y, z - 0.004) for xx in np.linspace(x, x - distance, 50)]
                 + [(x - distance, y, zz) for zz in np.linspace(z - 0.004, z + 0.08, 25)])
    q = robot.ik("right", palm_down(*waypoints[0], yaw))
    rows = []
    for w in waypoints:
        q = robot.ik("right", palm_down(*w, yaw), q)
        assert q is not None
        full = robot.home()
        full[7:] = q
        rows.append(full)
    return JointTrajectory(np.array(rows), dt=0.04, label="pull")


def test_execution_moves_the_object_by_contact_deterministically(backend):
    traj = _pull_trajectory(backend)
    results = []
    for _ in range(2):
        backend.reset(3)
        res = backend.execute(traj)
        assert res.ok, res.reason
        results.append((res.object_pose_after, backend.robot_configuration()))
        np.testing.assert_allclose(res.achieved_T_o @ res.object_pose_before, res.object_pose_after, atol=1e-12)
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
    moved = results[0][0][:3, 3] - parse_task(task_dict()).start_pose()[:3, 3]
    assert abs(moved[0] + 0.1) < 0.015 and abs(moved[1]) < 0.015, f"a 10 cm pull moved the box by {moved}"
    np.testing.assert_allclose(backend.robot_configuration(), traj.q[-1], atol=0.02)


def test_snapshot_restore_and_contacts(backend):
    snap = backend.snapshot()
    state = _world_state(backend)
    assert backend.contacts("object", "table") > 0
    assert backend.contacts("palm_right", "object") == 0
    backend.set_object_pose(make_transform(rotation_about([1, 0, 0], 0.3), [0.4, 0.0, 0.3]))
    q = backend.robot.home()
    q[0] += 0.2
    backend.set_robot_configuration(q)
    backend.step(0.3)
    assert backend.contacts("object", "table") == 0 or backend.object_pose()[2, 3] < 0.2
    backend.restore(snap)
    np.testing.assert_allclose(backend.object_pose(), state[0], atol=1e-9)
    np.testing.assert_allclose(backend.robot_configuration(), state[1], atol=1e-9)
    backend.step(0.2)  # the restored joint targets hold the arms where they were
    np.testing.assert_allclose(backend.robot_configuration(), state[1], atol=2e-3)


def test_contact_force_of_a_resting_object_is_its_weight(backend):
    """``contact_force`` sums the normal forces of a pair: the 0.2 kg box resting on the
    table is held up by its weight, and nothing presses the palms."""
    backend.step(0.2)
    weight = 0.2 * 9.81
    assert backend.contact_force("object", "table") == pytest.approx(weight, rel=0.15)
    assert backend.contact_force("palm_right", "object") == 0.0
    with pytest.raises(RpoError, match="unknown body name"):
        backend.contact_force("object", "no_such_body")


def test_a_failed_convex_decomposition_warns_and_gives_none(tmp_path):
    """Both backends decompose through ``_vhacd.decompose``: a mesh VHACD cannot read is
    a warning naming it and ``None`` (the caller falls back to the convex hull)."""
    from rpo_plugins.backends._vhacd import decompose

    src = tmp_path / "bad.obj"
    src.write_text("this is not a mesh\n")
    with pytest.warns(UserWarning, match="convex decomposition of the bad mesh"):
        assert decompose(src, tmp_path / "out.obj", tmp_path / "vhacd.log", "the bad mesh") is None
