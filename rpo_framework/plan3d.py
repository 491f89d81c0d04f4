"""The plan as a 3D scene, ``plan.glb`` (glTF 2.0 binary, written with trimesh).

Nodes under the scene's root (``world``):

* ``surfaces``: one box per support surface (``surface_<name>``, its top slab);
* ``observed_cloud``: the object's cloud as the cameras first saw it (dark grey points);
* one node per planned step, named ``step_<i>_<skill>`` (``i`` from 1), holding
  ``step_<i>_<skill>_cloud``, the object's planned cloud after the step (points in the
  step's colour), and ``step_<i>_<skill>_palm_<arm>``, a box the size of the palm's pad
  (:data:`rpo_framework.robot.PALM_BOXES`) at each planned contact pose ``T_pc``, in a
  darker shade of the same colour.

World frame, metres, z up, as everywhere in rpo. Any glTF viewer opens it (Blender, the
online viewers at gltf-viewer.donmccurdy.com or 3dviewer.net, ``trimesh.load``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

#: Step colours (RGB, matplotlib's tab10), cycled.
STEP_COLORS = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
                        [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]], np.uint8)
OBSERVED_COLOR = (60, 60, 60)
SURFACE_COLOR = (170, 140, 105)


def step_node_name(index: int, skill: str) -> str:
    """The node of step ``index`` (0-based) of the plan."""
    return f"step_{index + 1}_{skill}"


def _points(P: np.ndarray, rgb: Any) -> Any:
    import trimesh

    P = np.asarray(P, float).reshape(-1, 3)
    colors = np.tile([*rgb, 255], (len(P), 1)).astype(np.uint8)
    return trimesh.PointCloud(P, colors=colors)


def _box(extents: Any, T: np.ndarray, rgb: Any) -> Any:
    import trimesh

    mesh = trimesh.creation.box(extents=extents, transform=T)
    mesh.visual.face_colors = [*rgb, 255]
    return mesh


def _surface_box(s: Any) -> Any:
    """The top slab of a surface (``size``: x, y, thickness; top-face centre ``top``)."""
    from .geometry import make_transform, rpy_to_matrix

    sx, sy, th = s.size
    T = make_transform(rpy_to_matrix([0.0, 0.0, np.radians(s.yaw_deg)]), np.asarray(s.top, float))
    return _box([sx, sy, th], T @ make_transform(p=[0.0, 0.0, -th / 2]), SURFACE_COLOR)


def _palm_box(T_pc: np.ndarray, rgb: Any) -> Any:
    from .geometry import make_transform
    from .robot import PALM_BOXES

    lo, hi = np.array([b[0] for b in PALM_BOXES[0]]), np.array([b[1] for b in PALM_BOXES[0]])
    return _box(hi - lo, np.asarray(T_pc, float) @ make_transform(p=(lo + hi) / 2), rgb)


def plan_scene(surfaces: list[Any], observed: np.ndarray | None, steps: list[Any]) -> Any:
    """The :class:`trimesh.Scene` of a plan: ``surfaces`` (the task's
    :class:`~rpo_framework.scene.Surface` list), the observed object cloud and the plan's
    steps (:class:`~rpo_framework.planner.PlanStep`); see the module notes."""
    import trimesh

    scene = trimesh.Scene()
    root = scene.graph.base_frame

    def group(name: str) -> str:
        scene.graph.update(frame_from=root, frame_to=name, matrix=np.eye(4))
        return name

    g = group("surfaces")
    for s in surfaces:
        name = f"surface_{s.name}"
        scene.add_geometry(_surface_box(s), node_name=name, geom_name=name, parent_node_name=g)
    if observed is not None and len(observed):
        scene.add_geometry(_points(observed, OBSERVED_COLOR), node_name="observed_cloud", geom_name="observed_cloud",
                           parent_node_name=root)
    for i, st in enumerate(steps):
        rgb = STEP_COLORS[i % len(STEP_COLORS)]
        node = group(step_node_name(i, st.skill))
        scene.add_geometry(_points(st.cloud_after.points, rgb), node_name=f"{node}_cloud", geom_name=f"{node}_cloud",
                           parent_node_name=node)
        dark = (rgb.astype(float) * 0.6).astype(np.uint8)
        for arm, T in st.params.T_pc.items():
            name = f"{node}_palm_{arm}"
            scene.add_geometry(_palm_box(T, dark), node_name=name, geom_name=name, parent_node_name=node)
    return scene


def write_plan_glb(path: Path, surfaces: list[Any], observed: np.ndarray | None, steps: list[Any]) -> Path:
    """Write :func:`plan_scene` as glTF binary to ``path``."""
    path = Path(path)
    path.write_bytes(plan_scene(surfaces, observed, steps).export(file_type="glb"))
    return path
