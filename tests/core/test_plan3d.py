"""plan.glb: written with trimesh and loaded back, one node per step named after it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
import yaml

from rpo_framework.geometry import make_transform, rpy_to_matrix, transform_points
from rpo_framework.interfaces import CloudState, SkillParams
from rpo_framework.plan3d import plan_scene, write_plan_glb
from rpo_framework.planner import PlanStep
from rpo_framework.task import parse_task

ROOT = Path(__file__).resolve().parents[2]


def cloud(P):
    return CloudState(points=P, points_ds=P[::4], T_from_root=np.eye(4), root_id=0, surface="table")


def two_step_plan():
    g = np.linspace(-0.03, 0.03, 5)
    P = np.array(np.meshgrid(g, g, g)).reshape(3, -1).T + [0.4, -0.2, 0.13]
    T1 = make_transform(rpy_to_matrix([0, 0, 0.4]), [0.0, 0.15, 0.0])
    T2 = make_transform(rpy_to_matrix([np.pi / 2, 0, 0]), [0.0, 0.0, 0.01])
    P1 = transform_points(T1, P)
    P2 = transform_points(T2, P1)
    pc = make_transform(rpy_to_matrix([np.pi / 2, 0, 0]), [0.43, -0.2, 0.15])
    steps = [PlanStep("pull_right", SkillParams(T_o=T1, T_pc={"right": pc}), cloud(P), cloud(P1)),
             PlanStep("grasp_reorient", SkillParams(T_o=T2, T_pc={"left": pc @ make_transform(p=[0, 0.1, 0]),
                                                                   "right": pc}), cloud(P1), cloud(P2))]
    return P, steps


def test_plan_glb_round_trip(tmp_path):
    task = parse_task(yaml.safe_load((ROOT / "tasks" / "bookshelf.yaml").read_text()))
    P, steps = two_step_plan()
    path = write_plan_glb(tmp_path / "plan.glb", task.surfaces, P, steps)
    scene = trimesh.load(path)
    assert isinstance(scene, trimesh.Scene)
    nodes = set(scene.graph.nodes)
    assert {"step_1_pull_right", "step_2_grasp_reorient", "observed_cloud", "surfaces"} <= nodes
    parents = scene.graph.transforms.parents
    assert parents["step_1_pull_right_cloud"] == "step_1_pull_right"
    assert parents["step_1_pull_right_palm_right"] == "step_1_pull_right"
    assert {parents[f"step_2_grasp_reorient_palm_{a}"] for a in ("left", "right")} == {"step_2_grasp_reorient"}
    # two surfaces (table, shelf), the observed cloud, per step its cloud and a box per palm
    assert len(scene.geometry) == 2 + 1 + (1 + 1) + (1 + 2)
    clouds = {n: scene.geometry[n] for n in ("observed_cloud", "step_1_pull_right_cloud", "step_2_grasp_reorient_cloud")}
    assert all(isinstance(c, trimesh.PointCloud) for c in clouds.values())
    world = {n: transform_points(scene.graph.get(n)[0], np.asarray(c.vertices)) for n, c in clouds.items()}
    assert np.allclose(np.sort(world["step_2_grasp_reorient_cloud"], axis=0), np.sort(steps[1].cloud_after.points, axis=0),
                       atol=1e-5)
    colors = {n: tuple(np.asarray(c.colors)[0, :3]) for n, c in clouds.items()}
    assert len(set(colors.values())) == 3  # a colour per step, another for the observed cloud
    palm = scene.geometry["step_1_pull_right_palm_right"]
    assert isinstance(palm, trimesh.Trimesh) and palm.is_volume
    assert np.allclose(sorted(palm.extents), sorted([0.066, 0.013, 0.063]), atol=1e-4)  # the pad
    shelf = scene.geometry["surface_shelf"]
    s = task.surface("shelf")
    assert np.isclose(shelf.bounds[1][2], s.top_z, atol=1e-6)  # its top face where the task says


def test_an_empty_plan_has_the_surfaces_only():
    task = parse_task(yaml.safe_load((ROOT / "tasks" / "grasp_pull.yaml").read_text()))
    scene = plan_scene(task.surfaces, None, [])
    assert list(scene.geometry) == ["surface_table"]
