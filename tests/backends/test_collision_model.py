"""The robot's collision model: padded convex hulls of the arm links and of the body's slabs.

``rpo_framework/assets/make_urdf.py`` writes every arm link and the robot body (a low
plinth in front, a narrow torso, the shoulder housings; one convex mesh per horizontal
slab) as convex meshes padded by 5 mm; the palms and gel pads stay boxes. The old model,
axis-aligned boxes of the links' extents and a solid body block (x <= 0.135, |y| <= 0.2, up
to 16 cm above the table), rejected the forearm poses in front of the plinth that the real
robot reaches. Every test runs on both simulator backends, through the
:class:`~rpo_framework.interfaces.Robot` collision query (``in_collision``) and the robots'
documented ``link_pose`` extra.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from importlib import resources

import numpy as np
import pytest

from rpo_framework.geometry import make_transform
from rpo_framework.scene import TABLE_TOP_Z
from rpo_framework.task import parse_task
from test_backends import BACKENDS, _backend_class

SUFFIX = {"left": "l", "right": "r"}

#: Arm configurations (7 joint values in ``arm_joint_order``) with the tip frame at a
#: palm-down pose (gel facing the table, fingers at ``yaw``): ``(x, y, z, yaw_deg)``.
#: Forearm in front of the plinth: tip at (0.28, -+0.10, 0.14), yaw -+30 deg; the wrist
#: (yumi_link_6) hangs 9 cm above the table at x = 0.117, inside the old body block.
FOREARM_LOW = {
    "right": ([1.0774, -1.8426, -1.9876, 0.3724, -2.3388, -0.8859, -2.1518], (0.28, -0.10, 0.14, 30.0)),
    "left": ([-1.0795, -1.8469, 1.9849, 0.3727, 2.3443, -0.8825, -0.9937], (0.28, 0.10, 0.14, -30.0)),
}
#: The gel pressed 1.5 cm into the top of the plinth (its top is 6 cm above the table at
#: x = 0.05), and the same palm hovering 1.5 cm above it.
PALM_IN_PLINTH = {
    "right": ([1.4925, -1.2085, -2.1011, 0.4466, -1.1954, 1.5337, 2.5303], (0.05, -0.10, 0.145, 180.0)),
    "left": ([-1.769, -1.1893, 2.4531, 0.3758, -2.0149, -1.2126, -2.5114], (0.05, 0.10, 0.145, 180.0)),
}
PALM_OVER_PLINTH = {
    "right": ([1.4348, -1.148, -2.0632, 0.5742, -1.1666, 1.5148, 2.5782], (0.05, -0.10, 0.175, 180.0)),
    "left": ([-1.731, -1.112, 2.4306, 0.5248, -2.0154, -1.1801, -2.5752], (0.05, 0.10, 0.175, 180.0)),
}


def palm_down(x: float, y: float, z: float, yaw_deg: float = 0.0) -> np.ndarray:
    """Tip pose with the gel pad facing down (tip +y = world +z), fingers at ``yaw_deg``."""
    yaw = np.radians(yaw_deg)
    z_axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    y_axis = np.array([0.0, 0.0, 1.0])
    return make_transform(np.stack([np.cross(y_axis, z_axis), y_axis, z_axis], axis=1), [x, y, z])


@pytest.fixture(scope="module", params=BACKENDS)
def backend(request):
    """One scene per backend (a box on the table, well away from the body); the tests
    only query collisions, which leave the scene unchanged."""
    task = parse_task({
        "name": "collision_model_test",
        "surfaces": [{"name": "table", "kind": "table"}],
        "object": {"shape": {"type": "cuboid", "size": [0.06, 0.08, 0.05]},
                   "start": {"surface": "table", "xy": [0.45, 0.0], "yaw_deg": 0}},
        "goal": {"relative": {"xyz": [-0.1, 0.0, 0.0]}},
        "skeleton": ["pull_right"],
    })
    b = _backend_class(request.param)(**task.backend_settings)
    b.build_scene(task)
    yield b
    b.close()


def _configuration(robot, arms: dict[str, list[float]]) -> np.ndarray:
    q = robot.home()
    for arm, q_arm in arms.items():
        q[robot.arm_slice(arm)] = q_arm
    return q


def _check_tip(robot, arm: str, q_arm, pose) -> None:
    """The hard-coded configuration still puts the tip where its comment says."""
    T = robot.fk(arm, np.asarray(q_arm, float))
    np.testing.assert_allclose(T[:3, 3], pose[:3], atol=1e-3)
    np.testing.assert_allclose(T[:3, :3], palm_down(*pose)[:3, :3], atol=1e-2)


# ------------------------------------------------------------------------ the model


def test_arm_links_and_body_are_padded_convex_meshes():
    import trimesh

    assets = resources.files("rpo_framework").joinpath("assets")
    root = ET.fromstring(assets.joinpath("yumi_palms.urdf").read_text())
    links = {link.get("name"): link for link in root.findall("link")}
    meshed = [f"yumi_link_{i}_{s}" for i in range(1, 8) for s in "lr"] + ["yumi_body"]
    for name in meshed:
        files = [m.get("filename") for m in links[name].findall("collision/geometry/mesh")]
        assert files and not links[name].findall("collision/geometry/box"), name
        for f in files:
            with resources.as_file(assets.joinpath(*f.split("/"))) as path:
                mesh = trimesh.load(str(path), force="mesh")
            assert mesh.is_watertight and mesh.is_winding_consistent and mesh.is_convex, f
            assert 4 <= len(mesh.vertices) <= 255, f  # PhysX's limit for one convex mesh
    assert len(links["yumi_body"].findall("collision")) >= 5  # slabs, not one block
    for name in ("yumi_palm_l", "yumi_palm_r", "yumi_gel_l", "yumi_gel_r"):
        assert links[name].findall("collision/geometry/box") and not links[name].findall("collision/geometry/mesh")


# ------------------------------------------------------------------------ queries


def test_home_is_collision_free(backend):
    robot = backend.robot
    assert not robot.in_collision(robot.home())
    assert not robot.in_collision(robot.home(), check_object=False)
    # where the physics scene settled (the skills' retract goes back to home)
    assert not robot.in_collision(backend.robot_configuration())


@pytest.mark.parametrize("arm", ["left", "right"])
def test_forearm_in_front_of_the_plinth_is_free(backend, arm):
    robot = backend.robot
    q_arm, pose = FOREARM_LOW[arm]
    _check_tip(robot, arm, q_arm, pose)
    q = _configuration(robot, {arm: q_arm})
    wrist = robot.link_pose(f"yumi_link_6_{SUFFIX[arm]}", q)[:3, 3]
    # In front of the plinth, low: inside the old solid body block (x <= 0.135, |y| <= 0.2,
    # up to 16 cm above the table), which also held the origin of the old wrist box.
    assert 0.10 <= wrist[0] <= 0.135 and abs(wrist[1]) <= 0.2
    assert 0.08 <= wrist[2] - TABLE_TOP_Z <= 0.12
    report = robot.in_collision(q)
    assert not report, report.pairs


def test_both_forearms_in_front_of_the_plinth_are_free(backend):
    robot = backend.robot
    q = _configuration(robot, {arm: FOREARM_LOW[arm][0] for arm in ("left", "right")})
    report = robot.in_collision(q)
    assert not report, report.pairs


@pytest.mark.parametrize("arm", ["left", "right"])
def test_palm_pressed_into_the_body_collides(backend, arm):
    robot = backend.robot
    pair = ("palm_left", "robot_body") if arm == "left" else ("palm_right", "robot_body")
    q_arm, pose = PALM_IN_PLINTH[arm]
    _check_tip(robot, arm, q_arm, pose)
    q = _configuration(robot, {arm: q_arm})
    report = robot.in_collision(q)
    assert report.collides and pair in report.pairs, report.pairs
    assert pair not in robot.in_collision(q, allow=[pair]).pairs
    # 3 cm higher (1.5 cm above the plinth) the same palm is free
    q_arm, pose = PALM_OVER_PLINTH[arm]
    _check_tip(robot, arm, q_arm, pose)
    report = robot.in_collision(_configuration(robot, {arm: q_arm}))
    assert not report, report.pairs
