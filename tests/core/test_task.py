"""Task files: valid ones load, malformed ones give one message, exit 2, no traceback."""

import copy
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import yaml

import doubles
from rpo_framework import registry as registry_mod
from rpo_framework.cli import main
from rpo_framework.errors import RpoError
from rpo_framework.registry import Registry
from rpo_framework.task import load_task, parse_task

BASE = {
    "name": "t",
    "backend": "null",
    "surfaces": [{"name": "table", "kind": "table"},
                 {"name": "shelf", "size": [0.2, 0.4, 0.02], "top": [0.45, 0.3, 0.3]}],
    "object": {"shape": {"type": "cuboid", "size": [0.05, 0.06, 0.07]},
               "start": {"surface": "table", "xy": [0.35, -0.1], "yaw_deg": 20}},
    "goal": {"relative": {"xyz": [0.1, 0.0, 0.0]}},
    "skeleton": ["planar"],
    "samplers": {"default": "random_planar"},
}


@pytest.fixture(autouse=True)
def test_registry(monkeypatch):
    reg = Registry(load_entry_points=False, plugins=[doubles])
    monkeypatch.setattr(registry_mod, "_default", reg)
    return reg


def write(tmp_path, data, name="task.yaml"):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


def edit(**changes):
    d = copy.deepcopy(BASE)
    for path, value in changes.items():
        keys = path.split("__")
        node = d
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        if value is DELETE:
            del node[keys[-1]]
        else:
            node[keys[-1]] = value
    return d


DELETE = object()

MALFORMED = [
    ("size_two_numbers", edit(object__shape__size=[0.05, 0.06]), "object.shape.size: expected 3 positive numbers"),
    ("size_negative", edit(object__shape__size=[0.05, -0.06, 0.1]), "object.shape.size: expected 3 positive numbers"),
    ("size_text", edit(object__shape__size="big"), "object.shape.size: expected 3 positive numbers"),
    ("unknown_top_key", {**BASE, "skeletn": ["planar"]}, "skeletn: unknown key"),
    ("unknown_nested_key", edit(object__shape={"type": "cuboid", "size": [0.1, 0.1, 0.1], "colour": 1}),
     "object.shape.colour: unknown key"),
    ("missing_name", edit(name=DELETE), "name: required key is missing"),
    ("missing_object", edit(object=DELETE), "object: required key is missing"),
    ("unknown_shape", edit(object__shape={"type": "sphere", "radius": 0.1}), "object.shape"),
    ("cylinder_no_radius", edit(object__shape={"type": "cylinder", "height": 0.1}), "object.shape.radius: required key"),
    ("mesh_missing_file", edit(object__shape={"type": "mesh", "file": "nope.obj"}), "mesh file not found"),
    ("start_neither", edit(object__start={"yaw_deg": 3}), "object.start"),
    ("start_unknown_surface", edit(object__start={"surface": "floor", "xy": [0.3, 0]}),
     "object.start.surface: unknown surface 'floor'"),
    ("goal_two_kinds", edit(goal={"relative": {"xyz": [0, 0, 0]}, "pose": {"position": [0.3, 0, 0.2]}}),
     "goal: give exactly one of pose, stable or relative"),
    ("goal_empty", edit(goal={}), "goal: give exactly one"),
    ("goal_off_surfaces", edit(goal={"relative": {"xyz": [3.0, 0, 0]}}), "off every surface"),
    ("start_off_surface", edit(object__start={"surface": "table", "xy": [2.0, 0.0]}), "off the surface"),
    ("skeleton_empty", edit(skeleton=[]), "skeleton"),
    ("unknown_skill", edit(skeleton=["planar", "fly"]), "skeleton.1.skill: unknown skill 'fly'"),
    ("unknown_sampler", edit(samplers={"default": "magic"}), "samplers.default: unknown sampler 'magic'"),
    ("unknown_backend", edit(backend="gazebo"), "backend: unknown backend 'gazebo'"),
    ("unknown_precondition", {**BASE, "preconditions": {"planar": ["levitating"]}},
     "preconditions.planar.0.name: unknown precondition 'levitating'"),
    ("k_max_zero", {**BASE, "planner": {"k_max": 0}}, "planner.k_max"),
    ("timeout_negative", {**BASE, "planner": {"timeout_s": -1}}, "planner.timeout_s"),
    ("box_surface_no_size", edit(surfaces=[{"name": "table", "kind": "table"}, {"name": "box", "top": [0.4, 0, 0.2]}]),
     "surfaces.1: a box surface needs size"),
    ("duplicate_surfaces", edit(surfaces=[{"name": "table", "kind": "table"}, {"name": "table", "kind": "table"}]),
     "duplicate names"),
    ("zero_quaternion", edit(goal={"pose": {"position": [0.3, 0, 0.2], "quat": [0, 0, 0, 0]}}), "goal.pose.quat"),
    ("width_text", {**BASE, "perception": {"width": "wide"}}, "perception.width"),
    ("bad_yaml", "name: t\nobject: [unclosed\n", "not valid YAML (line"),
    ("top_level_list", "- 1\n- 2\n", "expected a mapping"),
    ("size_nan", edit(object__shape__size=[float("nan"), 0.06, 0.07]), "object.shape.size: expected 3 finite"),
    ("box_100m", edit(object__shape__size=[100, 0.06, 0.07]), "object.shape.size: each side must be within [0.005, 0.6] m"),
    ("timeout_inf", {**BASE, "planner": {"timeout_s": float("inf")}}, "planner.timeout_s: Input should be a finite number"),
    ("xy_far", edit(object__start={"surface": "table", "xy": [50.0, 0.0]}), "object.start.xy: each coordinate"),
    ("setting_nan", {**BASE, "skill_settings": {"planar": {"step": float("nan")}}},
     "skill_settings: planar.step: not a finite number"),
    ("duplicate_key", "name: t\nname: u\n", "duplicate key 'name'"),
]


@pytest.mark.parametrize("name,data,expected", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_task_one_message_exit_2(tmp_path, capsys, name, data, expected):
    path = write(tmp_path, data)
    code = main(["validate", str(path)])
    captured = capsys.readouterr()
    assert code == 2
    assert expected in captured.err, captured.err
    assert "Traceback" not in captured.err + captured.out
    assert captured.err.startswith("error: ") and captured.err.count("error: ") == 1


def test_at_least_twenty_malformed_cases():
    assert len(MALFORMED) >= 20


def test_every_problem_reported_at_once(tmp_path):
    data = edit(object__shape__size=[1], backend="gazebo", skeleton=["fly"])
    data["plannr"] = {}
    with pytest.raises(RpoError) as exc:
        load_task(write(tmp_path, data), registry=registry_mod._default)
    msg = str(exc.value)
    assert "object.shape.size" in msg and "plannr: unknown key" in msg
    data = edit(backend="gazebo", skeleton=["fly"])
    with pytest.raises(RpoError) as exc:
        load_task(write(tmp_path, data), registry=registry_mod._default)
    assert "backend: unknown backend" in str(exc.value) and "skeleton.0.skill: unknown skill" in str(exc.value)


def test_valid_task_and_overrides(tmp_path, capsys):
    path = write(tmp_path, BASE)
    assert main(["validate", str(path)]) == 0
    assert "valid task" in capsys.readouterr().out
    t = load_task(path, ["planner.k_max=3", "samplers.default=random_planar", "object.start.xy=[0.3, 0.1]",
                         "skeleton.0=planar"])
    assert t.planner.k_max == 3 and t.object.start.xy == [0.3, 0.1]
    assert main(["validate", str(path), "--set", "planner.k_max=0"]) == 2
    assert "planner.k_max" in capsys.readouterr().err
    assert main(["validate", str(path), "--set", "skeleton.7=planar"]) == 2
    assert "--set skeleton.7: no such place" in capsys.readouterr().err


def test_poses_rest_on_their_surface():
    t = parse_task(edit(goal={"stable": {"surface": "shelf", "xy": [0.45, 0.3], "rpy_deg": [90, 0, 0]}}))
    start, goal = t.start_pose(), t.goal_pose()
    assert start[2, 3] == pytest.approx(0.1 + 0.035)
    assert goal[2, 3] == pytest.approx(0.3 + 0.03)  # rolled 90° about x: the 0.06 side is vertical
    T_des = t.desired_transform()
    np.testing.assert_allclose(T_des @ start, goal, atol=1e-12)
    t2 = parse_task(edit(object__shape={"type": "cylinder", "radius": 0.03, "height": 0.1}))
    assert t2.start_pose()[2, 3] == pytest.approx(0.15)


def test_validate_cli_subprocess_has_no_traceback(tmp_path):
    path = write(tmp_path, textwrap.dedent("""
        name: t
        object: {shape: {type: cuboid, size: [1, 2]}, start: {surface: table, xy: [0.3, 0]}}
        goal: {relative: {}}
        skeleton: [pull_right]
    """))
    r = subprocess.run([sys.executable, "-m", "rpo_framework.cli", "validate", str(path)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "object.shape.size: expected 3 positive numbers" in r.stderr
    assert "Traceback" not in r.stderr


def test_goal_poses_include_the_shapes_symmetries():
    from rpo_framework.scene import shape_symmetries
    from rpo_framework.task import parse_task

    raw = {"name": "t", "surfaces": [{"name": "table", "kind": "table"}],
           "object": {"shape": {"type": "cuboid", "size": [0.1, 0.08, 0.05]}, "start": {"surface": "table", "xy": [0.4, 0.0]}},
           "goal": {"stable": {"surface": "table", "xy": [0.4, 0.1], "yaw_deg": 30}},
           "skeleton": ["pull_right"]}
    task = parse_task(raw)
    poses = task.goal_poses()
    assert len(poses) == 4
    np.testing.assert_allclose(poses[0], task.goal_pose())
    for G in poses[1:]:  # same centre, a half-turn away
        np.testing.assert_allclose(G[:3, 3], poses[0][:3, 3])
        R = poses[0][:3, :3].T @ G[:3, :3]
        assert np.isclose(np.trace(R), -1.0)
    # the cuboid's corners map onto themselves
    half = np.array([0.05, 0.04, 0.025])
    corners = np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T * half
    for S in shape_symmetries(task.object.shape):
        moved = corners @ S[:3, :3].T
        assert {tuple(np.round(c, 9)) for c in moved} == {tuple(np.round(c, 9)) for c in corners}


def test_yaml_loading_is_bounded():
    from rpo_framework.task import MAX_YAML_DEPTH, MAX_YAML_NODES, safe_load_yaml

    assert safe_load_yaml("a: &x [1, 2]\nb: *x\n") == {"a": [1, 2], "b": [1, 2]}
    assert safe_load_yaml("[" * (MAX_YAML_DEPTH - 1) + "]" * (MAX_YAML_DEPTH - 1)) is not None
    with pytest.raises(yaml.YAMLError, match="nested deeper"):
        safe_load_yaml("[" * (MAX_YAML_DEPTH + 1) + "]" * (MAX_YAML_DEPTH + 1))
    # aliases do not nest deeper than the limit either
    with pytest.raises(yaml.YAMLError, match="nested deeper"):
        safe_load_yaml("a: &a " + "[" * 40 + "]" * 40 + "\nb: " + "[" * 40 + "*a" + "]" * 40)
    width = int(np.ceil(MAX_YAML_NODES ** 0.25)) + 1  # four levels of `width` aliases: more than the cap
    doc = "a0: &a0 [" + ", ".join(["x"] * width) + "]\n" + "".join(
        f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]\n" for i in range(1, 4))
    with pytest.raises(yaml.YAMLError, match="anchors and aliases"):
        safe_load_yaml(doc)
    with pytest.raises(yaml.YAMLError, match="refers to a value that contains it"):
        safe_load_yaml("&r {a: *r}")
    assert safe_load_yaml("base: &b {x: 1}\nderived: {<<: *b, y: 2}") == {"base": {"x": 1}, "derived": {"x": 1, "y": 2}}
