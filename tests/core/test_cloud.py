"""Planning from a user's cloud (``rpo_framework.cloud``): the loader, ``--cloud-frame``,
the cloud's object (surface, hull, frame, goal), the planning scene, and bad clouds (one
message, exit status 2). The slow end-to-end run is in ``tests/test_cloud_run.py``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from rpo_framework.cli import main
from rpo_framework.cloud import (MIN_CLOUD_POINTS, cloud_goal_poses, cloud_object, load_cloud_object,
                                 open_cloud_session, parse_frame, planning_task, read_cloud, run_cloud_task,
                                 save_cloud)
from rpo_framework.errors import RpoError
from rpo_framework.geometry import from_pose7, invert, pose_error, rpy_to_matrix, transform_points
from rpo_framework.perception import OBJECT_VOXEL, voxel_downsample
from rpo_framework.report import write_outputs
from rpo_framework.scene import MeshShape
from rpo_framework.task import load_task

ROOT = Path(__file__).resolve().parents[2]
TASK = ROOT / "tasks" / "pull_grasp.yaml"


@pytest.fixture(scope="module")
def task():
    return load_task(TASK)


def box_cloud(task, n=4000, pose=None, seed=0) -> np.ndarray:
    """Points on the five faces of the task's box that cameras above can see (not the
    bottom), at ``pose`` (default: the task's start pose)."""
    size = np.asarray(task.object.shape.size, float)
    mesh = trimesh.creation.box(extents=size)
    P, _ = trimesh.sample.sample_surface(mesh, n * 2, seed=seed)
    P = P[P[:, 2] > -size[2] / 2 + 1e-6][:n]
    return transform_points(task.start_pose() if pose is None else pose, P)


def cli(capfd, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    captured = capfd.readouterr()
    return code, captured.out, captured.err


# --------------------------------------------------------------------------- reading


@pytest.mark.parametrize("name", ["c.ply", "c.pcd", "c.npy", "C.PLY"])
def test_formats_round_trip(tmp_path, task, name):
    P = box_cloud(task, 500)
    save_cloud(tmp_path / name, P)
    Q = read_cloud(tmp_path / name)
    assert Q.shape == P.shape
    np.testing.assert_allclose(Q, P, atol=1e-6)  # .pcd stores float32


def _ply(text: str) -> bytes:
    return text.encode()


BAD_FILES = {
    "missing": (None, "cloud file not found"),
    "directory": ("dir", "is a directory"),
    "unknown suffix": (("c.xyz", b"0 0 0\n"), "unknown point-cloud format '.xyz'"),
    "no suffix": (("cloud", b"0 0 0\n"), "unknown point-cloud format '(no suffix)'"),
    "zero bytes": (("c.ply", b""), "the file is empty (0 bytes)"),
    "ply without points": (("c.ply", _ply("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                                          "property float y\nproperty float z\nend_header\n")), "no points read"),
    "not a ply": (("c.ply", b"this is not a point cloud\n" * 5), "no points read"),
    "not a pcd": (("c.pcd", b"\x00\x01garbage" * 10), "no points read"),
    "npy of one point per row of 2": (("c.npy", np.zeros((10, 2))), "expected an array of shape (N, 3)"),
    "npy empty": (("c.npy", np.zeros((0, 3))), "the cloud holds no points"),
    "npy of strings": (("c.npy", np.array([["a", "b", "c"]])), "expected an array of numbers"),
    "npy of objects": (("c.npy", np.array([[1, None, 2]], dtype=object)), "not a NumPy .npy array"),
    "npz named npy": (("c.npy", "npz"), "an .npz archive"),
    "not npy": (("c.npy", b"garbage garbage garbage"), "not a NumPy .npy array"),
}


def make_bad(tmp_path: Path, spec) -> Path:
    if spec is None:
        return tmp_path / "nope.ply"
    if spec == "dir":
        (tmp_path / "d.ply").mkdir()
        return tmp_path / "d.ply"
    name, content = spec
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str) and content == "npz":
        with open(path, "wb") as f:
            np.savez(f, points=np.zeros((200, 3)))
    else:
        with open(path, "wb") as f:
            np.save(f, content, allow_pickle=True)
    return path


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_files(tmp_path, case):
    spec, expected = BAD_FILES[case]
    with pytest.raises(RpoError, match=None) as exc:
        read_cloud(make_bad(tmp_path, spec))
    assert expected in str(exc.value)


def test_an_unreadable_file(tmp_path, monkeypatch):
    path = tmp_path / "c.ply"
    save_cloud(path, np.random.default_rng(0).random((200, 3)))
    real_open = open

    def deny(p, *a, **k):
        if str(p) == str(path):
            raise PermissionError(13, "Permission denied")
        return real_open(p, *a, **k)

    monkeypatch.setattr("builtins.open", deny)
    with pytest.raises(RpoError, match="cannot be read \\(permission denied\\)"):
        read_cloud(path)


@pytest.mark.parametrize("name", ["c.ply", "c.pcd", "c.npy"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_points(tmp_path, task, name, value):
    P = box_cloud(task, 300)
    P[[5, 17], 1] = value
    save_cloud(tmp_path / name, P)
    with pytest.raises(RpoError, match="2 of 300 points have NaN or infinite coordinates"):
        read_cloud(tmp_path / name)


# ---------------------------------------------------------------------------- frames


def test_frame_of_16_numbers_is_row_by_row():
    T = parse_frame("1,0,0,0.1, 0,1,0,0.2, 0,0,1,0.3, 0,0,0,1")
    np.testing.assert_allclose(T[:3, 3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(T[:3, :3], np.eye(3))


def test_frame_of_7_numbers_has_the_scalar_last():
    s = np.sqrt(0.5)
    T = parse_frame(f"0.1 0.2 0.3 0 0 {s} {s}")  # a quarter turn about z
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(parse_frame("0 0 0 0 0 0 2")[:3, :3], np.eye(3))  # normalised


def test_frame_files(tmp_path):
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix([0.1, -0.2, 0.3])
    T[:3, 3] = [0.5, -0.1, 0.2]
    np.save(tmp_path / "T.npy", T)
    np.testing.assert_allclose(parse_frame(str(tmp_path / "T.npy")), T)
    np.savetxt(tmp_path / "T.txt", T, header="camera to world")
    np.testing.assert_allclose(parse_frame(str(tmp_path / "T.txt")), T, atol=1e-12)
    (tmp_path / "p.txt").write_text("# x y z qx qy qz qw\n0.5, -0.1, 0.2, 0, 0, 0, 1\n")
    np.testing.assert_allclose(parse_frame(str(tmp_path / "p.txt"))[:3, 3], [0.5, -0.1, 0.2])


@pytest.mark.parametrize("spec,expected", [
    ("1 2 3 4 5", "expected 16 numbers (a 4x4 matrix, row by row) or 7"),
    ("a b c", "expected 16 numbers"),
    ("2,0,0,0, 0,2,0,0, 0,0,2,0, 0,0,0,1", "not rigid"),
    ("-1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1", "not rigid"),
    ("1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1", "last row must be 0 0 0 1"),
    ("0 0 0 0 0 0 0", "quaternion (qx, qy, qz, qw) is zero"),
    ("0 0 nan 0 0 0 1", "finite"),
    ("no/such/frame.npy", "file not found"),
])
def test_bad_frames(spec, expected):
    with pytest.raises(RpoError) as exc:
        parse_frame(spec)
    assert expected in str(exc.value)


def test_a_cloud_in_another_frame_comes_back_to_the_world(tmp_path, task):
    F = np.eye(4)
    F[:3, :3] = rpy_to_matrix([0.3, 0.2, -1.0])
    F[:3, 3] = [0.4, 0.1, 0.7]  # e.g. a camera's pose in the world
    P = box_cloud(task)
    save_cloud(tmp_path / "cam.ply", transform_points(invert(F), P))
    spec = " ".join(f"{v:.17g}" for v in F.ravel())
    obj = load_cloud_object(task, tmp_path / "cam.ply", spec)
    ref = cloud_object(task, P)
    cm, deg = pose_error(obj.pose, ref.pose)
    assert cm < 1e-6 and deg < 1e-6
    assert obj.summary()["frame"] == np.round(F, 9).tolist()


# ----------------------------------------------------------------------- the object


def test_the_object_of_a_box_cloud(task):
    obj = cloud_object(task, box_cloud(task))
    assert obj.surface == "table"
    cm, deg = pose_error(obj.pose, task.start_pose())
    assert cm < 0.2 and deg < 1e-6  # the start orientation; the centre from the cloud
    np.testing.assert_allclose(obj.hull.extents, task.object.shape.size, atol=0.003)
    world = transform_points(obj.pose, obj.hull.vertices)
    assert abs(world[:, 2].min() - task.surface("table").top_z) < 1e-9  # closed down to the table
    assert obj.hull.is_convex and obj.hull.volume > 0
    np.testing.assert_array_equal(obj.dense, voxel_downsample(obj.points, OBJECT_VOXEL))


def test_the_position_comes_from_the_cloud(task):
    moved = task.start_pose().copy()
    moved[:2, 3] += [0.05, 0.08]
    obj = cloud_object(task, box_cloud(task, pose=moved))
    cm, _ = pose_error(obj.pose, moved)
    assert cm < 0.2


def test_the_goal_is_the_tasks(task, tmp_path):
    obj = cloud_object(task, box_cloud(task))
    goals = cloud_goal_poses(task, obj, planning_task(task, obj, tmp_path / "hull.obj"))
    assert len(goals) == 4  # a cuboid's goal and its three half-turn equivalents
    cm, deg = pose_error(goals[0] @ invert(obj.pose), task.desired_transform())
    assert cm < 0.3 and deg < 1e-6


def test_a_relative_goal_is_relative_to_the_cloud(tmp_path):
    t = load_task(TASK, ["goal={relative: {xyz: [0.05, 0.1, 0], rpy_deg: [0, 0, 30]}}"])
    moved = t.start_pose().copy()
    moved[:2, 3] += [0.03, 0.04]
    obj = cloud_object(t, box_cloud(t, pose=moved))
    goals = cloud_goal_poses(t, obj, planning_task(t, obj, tmp_path / "hull.obj"))
    np.testing.assert_allclose(goals[0] @ invert(obj.pose), t.desired_transform(), atol=1e-9)


def test_a_cloud_on_a_shelf_rests_on_the_shelf():
    t = load_task(ROOT / "tasks" / "bookshelf.yaml")
    shelf = t.surface("shelf")
    size = np.asarray(t.object.shape.size, float)
    pose = shelf.top_frame() @ from_pose7([0, 0, size[2] / 2, 0, 0, 0, 1])
    P = transform_points(pose, trimesh.sample.sample_surface(trimesh.creation.box(extents=size), 6000, seed=1)[0])
    P = P[transform_points(invert(pose), P)[:, 2] > -size[2] / 2 + 1e-6]
    assert cloud_object(t, P).surface == "shelf"


# --------------------------------------------------------------------------- bad clouds


def bad_clouds(task) -> dict:
    P = box_cloud(task)
    flat = P.copy()
    flat[:, 2] = task.surface("table").top_z
    return {
        "too few points": (P[:MIN_CLOUD_POINTS - 30], f"too few points: {MIN_CLOUD_POINTS - 30} distinct points"),
        "duplicates are one point": (np.repeat(P[:50], 10, axis=0), "at least 100 are needed"),
        "in millimetres": (P * 1000.0, "is it in metres"),
        "above the table": (P + [0, 0, 0.10], "cm above the top of 'table'"),
        "below the table": (P - [0, 0, 0.03], "cm below the top of 'table'"),
        "off the table": (P + [1.5, 0, 0], "is over none of them (table)"),
        "flat": (flat, "each side must be within [0.005, 0.6] m"),
        "huge numbers": (P + [1e200, 0, 0], "far off the task's surfaces"),
    }


@pytest.mark.parametrize("case", ["too few points", "duplicates are one point", "in millimetres", "above the table",
                                  "below the table", "off the table", "flat", "huge numbers"])
def test_bad_clouds(task, case):
    P, expected = bad_clouds(task)[case]
    with pytest.raises(RpoError) as exc:
        cloud_object(task, P)
    assert expected in str(exc.value), str(exc.value)


def test_a_few_points_below_the_table_are_noise(task):
    P = box_cloud(task)
    P[:10, 2] -= 0.005
    assert cloud_object(task, P).surface == "table"


@pytest.mark.parametrize("command", ["plan", "run"])
@pytest.mark.parametrize("case", [*BAD_FILES, "nan", "too few points", "above the table", "off the table",
                                  "in millimetres", "bad frame", "frame without cloud"])
def test_bad_clouds_on_the_command_line(tmp_path, capfd, task, command, case):
    """One line on stderr, exit status 2, no traceback and nothing from Open3D's readers."""
    frame = []
    if case in BAD_FILES:
        path = make_bad(tmp_path, BAD_FILES[case][0])
        expected = BAD_FILES[case][1]
    elif case == "nan":
        P = box_cloud(task)
        P[3] = np.nan
        path, expected = save_cloud(tmp_path / "c.ply", P), "NaN or infinite"
    elif case in ("bad frame", "frame without cloud"):
        path, expected = save_cloud(tmp_path / "c.ply", box_cloud(task)), "--cloud-frame"
        frame = ["--cloud-frame", "1 2 3"]
    else:
        P, expected = bad_clouds(task)[case]
        path = save_cloud(tmp_path / "c.npy", P)
    args = [command, TASK, *([] if case == "frame without cloud" else ["--cloud", path]), *frame, "--json"]
    code, out, err = cli(capfd, *args)
    assert code == 2, err
    assert out == "" and "Traceback" not in err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert expected in err, err


# ------------------------------------------------------------------- planning scene


def test_the_planning_scene_has_the_hull_and_the_planner_sees_the_users_cloud(task):
    obj = cloud_object(task, box_cloud(task, seed=3))
    session = open_cloud_session(task, obj)
    try:
        cm, deg = pose_error(session.backend.object_pose(), obj.pose)
        assert cm < 1e-6 and deg < 1e-4
        shape = session.task.object.shape
        assert isinstance(shape, MeshShape) and shape.collision == "convex"
        assert session.task.object.mesh.volume == pytest.approx(obj.hull.volume, rel=1e-6)
        obs, root = session.observe_root()
        np.testing.assert_array_equal(obs.object_points, obj.dense)
        np.testing.assert_array_equal(root.points, obj.dense)
        assert root.points_ds.shape == (task.perception.n_points, 3)
        assert set(map(tuple, root.points_ds)) <= set(map(tuple, obj.dense))
        assert root.surface == "table" and len(obs.surface_points["table"]) > 100
        goals = session.goal_poses()
        assert len(goals) == 4
    finally:
        session.close()


def test_a_report_of_a_cloud_plan_goes_through_the_writer(task, tmp_path):
    """No plan within a tiny budget: the report still says what it was made from, and
    plan.json / stats.json / the scene picture are written by the one writer."""
    t = load_task(TASK, ["planner.timeout_s=0.001"])
    obj = cloud_object(t, box_cloud(t), source="box.ply")
    report = run_cloud_task(t, seed=0, execute=True, cloud=obj)
    assert report.plan is not None and not report.plan.found and not report.executed
    np.testing.assert_allclose(report.start_pose, obj.pose)
    write_outputs(report, tmp_path)
    import json

    plan = json.loads((tmp_path / "plan.json").read_text())
    assert plan["cloud"]["file"] == "box.ply" and plan["cloud"]["surface"] == "table"
    assert json.loads((tmp_path / "stats.json").read_text())["cloud"]["points"] == len(obj.points)
    assert (tmp_path / "scene_0_before.png").is_file()


def test_a_cloud_session_does_not_execute(task):
    session = open_cloud_session(task, cloud_object(task, box_cloud(task)))
    try:
        with pytest.raises(RuntimeError, match="only plans"):
            session.execute(None)
    finally:
        session.close()


def test_a_header_that_asks_for_a_trillion_points(tmp_path, task):
    """Open3D's PCD reader throws std::bad_alloc for it: one message, not a MemoryError."""
    save_cloud(tmp_path / "c.pcd", box_cloud(task, 300))
    data = (tmp_path / "c.pcd").read_bytes().replace(b"POINTS 300", b"POINTS 999999999999")
    (tmp_path / "c.pcd").write_bytes(data.replace(b"WIDTH 300", b"WIDTH 999999999999"))
    with pytest.raises(RpoError, match="(Open3D cannot read it|no points read)"):
        read_cloud(tmp_path / "c.pcd")


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".npy"])
def test_fuzzed_cloud_files_are_read_or_refused_in_one_message(tmp_path, task, suffix):
    """Byte flips, insertions and truncations of a good file (seeded): each is planned for
    or refused with an RpoError, never another exception."""
    good = save_cloud(tmp_path / f"good{suffix}", box_cloud(task, 400)).read_bytes()
    rng = np.random.default_rng(sum(map(ord, suffix)))
    outcomes = {"ok": 0, "refused": 0}
    for k in range(40):
        data = bytearray(good)
        for _ in range(int(rng.integers(1, 4))):
            kind, at = int(rng.integers(3)), int(rng.integers(len(data)))
            if kind == 0:
                data[at] ^= 1 << int(rng.integers(8))
            elif kind == 1:
                data[at:at] = bytes(rng.integers(0, 256, int(rng.integers(1, 16)), dtype=np.uint8))
            else:
                del data[at:]
        path = tmp_path / f"f{k}{suffix}"
        path.write_bytes(bytes(data))
        try:
            load_cloud_object(task, path)
            outcomes["ok"] += 1
        except RpoError as exc:
            assert str(exc) and "\n" not in str(exc)
            outcomes["refused"] += 1
    assert outcomes["refused"] > 0


# ------------------------------------------------------------------------ Python API


def test_the_api_plans_for_an_array_of_points(task):
    import rpo

    t = load_task(TASK, ["planner.timeout_s=0.001"])
    F = from_pose7([0.1, -0.2, 0.3, 0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    P = box_cloud(t)
    in_camera = transform_points(invert(F), P)
    with rpo.plan(t, cloud=in_camera, cloud_frame=F) as planned:
        assert planned.report.cloud["file"] == "(array)" and planned.report.cloud["frame"] is not None
        np.testing.assert_array_equal(planned.report.observation.object_points,
                                      voxel_downsample(transform_points(F, in_camera), OBJECT_VOXEL))
        assert not planned.found
        report = rpo.execute(planned)  # no plan: nothing runs, the planning scene is released
    assert planned.closed and not report.executed and not report.success


@pytest.mark.parametrize("kwargs,expected", [
    ({"cloud_frame": "0 0 0 0 0 0 1"}, "cloud_frame needs a cloud"),
    ({"cloud": object()}, "expected the path of a point-cloud file, an (N, 3) array"),
    ({"cloud": np.zeros((10, 2))}, "expected an array of shape (N, 3)"),
    ({"cloud": np.full((200, 3), np.nan)}, "200 of 200 points have NaN"),
    ({"cloud": "no/such.ply"}, "cloud file not found"),
])
def test_the_api_refuses_bad_clouds(kwargs, expected):
    import rpo

    with pytest.raises(rpo.RpoError) as exc:
        rpo.plan(TASK, **kwargs)
    assert expected in str(exc.value)
