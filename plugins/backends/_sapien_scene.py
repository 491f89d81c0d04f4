"""The SAPIEN backend's scenes: one SAPIEN scene holding a task (:class:`_Scene`), SAPIEN
imported on first use, and the physics tuning both of a backend's scenes share.

A backend (:mod:`~rpo_plugins.backends.sapien_backend`, whose module notes describe the
model: drives, friction pairs, collision groups) has two: the physics scene and the query
scene, a kinematic twin. Convex decomposition uses CoACD where it is installed, else
pybullet's VHACD (:mod:`~rpo_plugins.backends._vhacd`).
"""

from __future__ import annotations

import functools
import itertools
import math
import re
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from rpo_framework.errors import BackendUnavailable, RpoError
from rpo_framework.robot import absolute_mesh_paths, kinematic_urdf, robot_config, urdf_text
from rpo_framework.scene import Bottle, Cuboid, Cylinder, MeshShape

from ._common import ARM_NAMES, box_surface_geometry
from ._vhacd import decompose

INSTALL_HINT = "pip install 'rpo[sapien]'"

# ----------------------------------------------------------------------- physics tuning
#: Arm joint drives: stiffness (N m / rad), damping (N m s / rad); the force limit is the
#: robot facts' ``arm_control.max_force``.
ARM_STIFFNESS, ARM_DAMPING = 2.0e4, 4.0e2
#: Solver iterations (position, velocity) of the robot and the object.
SOLVER_ITERATIONS = (32, 4)
#: Contact offset (m) of every shape in the physics scene (PhysX makes contacts closer
#: than this) and of the query scene (smaller: only penetrations matter there).
CONTACT_OFFSET, QUERY_CONTACT_OFFSET = 0.005, 0.002
#: Friction of robot links other than the gel pads, and restitution of everything.
ROBOT_FRICTION, RESTITUTION = 0.5, 0.0
#: The palm compliance drives reach their force limit at this deflection (m).
COMPLIANCE_SATURATION = 5e-4
#: Contact points closer than this (m) count in ``contacts()`` (as pybullet's 1 mm).
CONTACT_COUNT_DISTANCE = 1e-3
#: Friction of the floor (pybullet's default lateral friction).
FLOOR_FRICTION = 0.5

_COLORS = {"robot": (0.85, 0.85, 0.87), "palm": (0.25, 0.45, 0.75), "gel": (0.15, 0.15, 0.15),
           "table": (0.72, 0.6, 0.45), "surface": (0.55, 0.42, 0.3), "floor": (0.6, 0.6, 0.62)}
_SKY = np.array([0.93, 0.95, 0.98])
_LIGHT = np.array([0.4, 0.2, 1.0]) / np.linalg.norm([0.4, 0.2, 1.0])

# Segmentation labels of the cameras: 0 anything else, these for what observe() segments.
_OBJECT_LABEL, _TABLE_LABEL, _SURFACE_LABEL0 = 1, 2, 10


# --------------------------------------------------------------------------- importing


@functools.lru_cache(maxsize=1)
def _sapien():
    """``(sapien, sapien.physx)``, imported on first use; a clear error when missing."""
    try:
        with warnings.catch_warnings():  # "Failed to find system libvulkan": harmless here
            warnings.simplefilter("ignore")
            import sapien
            import sapien.physx
    except ImportError as exc:
        raise BackendUnavailable(f"the sapien backend needs SAPIEN 3 ({INSTALL_HINT}): {exc}") from None
    return sapien, sapien.physx


@functools.lru_cache(maxsize=1)
def render_available() -> bool:
    """Whether SAPIEN finds a device it can render with (checked once per process)."""
    sapien, _ = _sapien()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sapien.render.RenderSystem()
    except Exception:  # "failed to find a rendering device" and the like
        return False
    return True


def _pair_friction(mu: float, mu_object: float, is_object: bool = False) -> float:
    """The PhysX material coefficient that makes PhysX's average of a contact pair equal
    pybullet's product: 0 for the object, ``2 * mu_object * mu`` for anything else (whose
    average with the object's 0 is ``mu_object * mu``)."""
    return 0.0 if is_object else 2.0 * float(mu_object) * float(mu)


# ------------------------------------------------------------------------------- helpers


def _pose(T: np.ndarray):
    sapien, _ = _sapien()
    return sapien.Pose(np.asarray(T, np.float32))


def _matrix(pose) -> np.ndarray:
    return np.asarray(pose.to_transformation_matrix(), float)


def _strip_visuals(text: str) -> str:
    """The robot description without ``<visual>`` blocks (SAPIEN's URDF loader builds
    visual bodies, which need a render system)."""
    return re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)


def _self_collision_groups(cfg: dict) -> dict[str, int]:
    """Word 2 of the collision groups of each robot link (see the module notes)."""
    sc, links = cfg["self_collision"], cfg["links"]
    skip = int(sc["skip_chain_distance"])
    bits: dict[str, int] = {}
    bit = itertools.count()
    for arm in ARM_NAMES:
        chain = list(links["arm"][arm]) + list(links["palm"][arm])
        for k in range(max(1, len(chain) - skip)):  # window k holds links k .. k + skip
            b = 1 << next(bit)
            for name in chain[k:k + skip + 1]:
                bits[name] = bits.get(name, 0) | b
    for a, b_ in sc["skip_pairs"]:
        b = 1 << next(bit)
        bits[a] = bits.get(a, 0) | b
        bits[b_] = bits.get(b_, 0) | b
    if next(bit) > 31:
        raise RuntimeError("sapien backend: too many self-collision filter groups")
    return bits


#: Word-2 bit of the query scene's static things (object, surfaces, table, robot body): the
#: query never needs their contacts with each other.
_QUERY_STATIC_BIT = 1 << 31


def _decompose(mesh) -> list[np.ndarray] | None:
    """Convex parts (vertex arrays) of a mesh: CoACD when installed (SAPIEN's own route),
    else pybullet's VHACD (a dependency of rpo); ``None`` when both fail."""
    import trimesh

    with tempfile.TemporaryDirectory(prefix="rpo_sapien_") as tmpdir:
        tmp = Path(tmpdir)
        src = tmp / "object.obj"
        mesh.export(str(src))
        try:
            import coacd  # noqa: F401

            from sapien.wrapper.coacd import do_coacd

            out = Path(do_coacd(str(src)))
        except ImportError:
            out = decompose(src, tmp / "object_vhacd.obj", tmp / "vhacd.log", "the object mesh")
        if out is None or not out.is_file() or out.stat().st_size == 0:
            return None
        # One connected component per convex part (vertices not merged across parts).
        loaded = trimesh.load(str(out), force="mesh", process=False)
        parts = [np.asarray(g.vertices, float) for g in loaded.split(only_watertight=False)]
    parts = [p for p in parts if len(p) >= 4]
    return parts or None


# --------------------------------------------------------------------------------- scene


_WORLD_SERIAL = itertools.count(1)


class _Scene:
    """One SAPIEN scene holding the task: robot, surfaces, object (and a floor in physics).

    ``kinematic`` (the query scene): the robot's palm joints are fixed, the object is
    kinematic, there is no floor, gravity is off, and shapes use the query contact offset.
    """

    def __init__(self, task: Any, kinematic: bool, time_step: float, tmpdir: Path,
                 object_parts: list[np.ndarray] | None, render: bool):
        sapien, px = _sapien()
        self.kinematic = kinematic
        self.serial = next(_WORLD_SERIAL)
        saved = px.get_scene_config()
        config = px.get_scene_config()
        config.enable_enhanced_determinism = True
        config.gravity = np.array([0.0, 0.0, 0.0 if kinematic else -9.81], np.float32)
        px.set_scene_config(config)
        try:
            self.system = px.PhysxCpuSystem()
        finally:
            px.set_scene_config(saved)
        systems = [self.system]
        self.render = bool(render and not kinematic)
        if self.render:
            systems.append(sapien.render.RenderSystem())
        self.scene = sapien.Scene(systems)
        self.scene.set_timestep(time_step)
        if self.render:
            self.scene.set_ambient_light([0.45, 0.45, 0.45])
            self.scene.add_directional_light([-0.4, -0.2, -1.0], [0.8, 0.8, 0.8])
        cfg = robot_config()
        self._px = px
        offset = QUERY_CONTACT_OFFSET if kinematic else CONTACT_OFFSET
        self._contact_offset = offset
        self._tmpdir = tmpdir
        self._mu_object = float(task.object.friction)

        # ---------------------------------------------------------------- robot
        text = urdf_text()
        if kinematic:
            text = kinematic_urdf(text)
        if not self.render:
            text = _strip_visuals(text)
        urdf = tmpdir / ("yumi_palms_kinematic.urdf" if kinematic else f"yumi_palms_{self.serial}.urdf")
        # Mesh collisions (the arm links, the body slabs) become one PhysX convex mesh each.
        urdf.write_text(absolute_mesh_paths(text))
        loader = self.scene.create_urdf_loader()
        loader.fix_root_link = True
        mu = _pair_friction(ROBOT_FRICTION, self._mu_object)
        loader.set_material(mu, mu, RESTITUTION)
        try:
            self.robot = loader.load(str(urdf))
        except Exception as exc:  # SAPIEN raises plain Exceptions from its loader
            raise BackendUnavailable(f"sapien: cannot load the robot description: {exc}") from None
        self.links = {link.name: link for link in self.robot.get_links()}
        self.link_index = {link.name: i for i, link in enumerate(self.robot.get_links())}
        self.joints = {j.name: j for j in self.robot.get_active_joints()}
        joint_names = [j.name for j in self.robot.get_active_joints()]
        order = [*cfg["arm_joint_order"]["left"], *cfg["arm_joint_order"]["right"]]
        self.arm_dof = np.array([joint_names.index(n) for n in order])
        self.arm_joints = [self.joints[n] for n in order]
        self.dof = len(joint_names)
        self.compliance_dof = {arm: [joint_names.index(n) for n in cfg["compliance"]["joints"][arm]]
                               for arm in ARM_NAMES} if not kinematic else {}
        self.tip_index = {arm: self.link_index[cfg["links"]["tip"][arm]] for arm in ARM_NAMES}
        links = cfg["links"]
        self.robot.set_solver_position_iterations(SOLVER_ITERATIONS[0])
        self.robot.set_solver_velocity_iterations(SOLVER_ITERATIONS[1])
        word2 = _self_collision_groups(cfg)
        static_links = {*links["body"], links["table"]}
        passive = {n for arm in ARM_NAMES for n in links["palm"][arm]}
        for link in self.robot.get_links():
            # The arm controller compensates gravity; the palms hang on their passive joints.
            link.disable_gravity = kinematic or link.name not in passive
            g2 = word2.get(link.name, 0) | (_QUERY_STATIC_BIT if kinematic and link.name in static_links else 0)
            for shape in link.get_collision_shapes():
                shape.set_collision_groups([1, 1, g2, 0])
                shape.set_contact_offset(offset)
                shape.set_rest_offset(0.0)

        table_name = next((s.name for s in task.surfaces if s.kind == "table"), "table")
        groups: dict[str, list[Any]] = {}
        for arm in ARM_NAMES:
            groups[f"arm_{arm}"] = [self.links[n] for n in links["arm"][arm]]
            groups[f"palm_{arm}"] = [self.links[n] for n in links["palm"][arm]]
        groups["robot_body"] = [self.links[n] for n in links["body"]]
        groups[table_name] = [self.links[links["table"]]]
        table_friction = next((s.friction for s in task.surfaces if s.kind == "table"),
                              cfg["table_lateral_friction"])
        self._set_friction(self.links[links["table"]], table_friction)
        for arm in ARM_NAMES:
            self._set_friction(self.links[links["gel"][arm]], cfg["gel_lateral_friction"])
        self.colors: dict[int, tuple] = {}
        for link in self.robot.get_links():
            kind = "gel" if "gel" in link.name else "palm" if "palm" in link.name else \
                "table" if link.name == links["table"] else "robot"
            self.colors[link.entity.per_scene_id] = _COLORS[kind]

        # ---------------------------------------------------------------- surfaces
        self.labels: dict[int, int] = {self.links[links["table"]].entity.per_scene_id: _TABLE_LABEL}
        self.surface_labels: dict[str, list[int]] = {table_name: [_TABLE_LABEL]}
        self.surface_bodies: list[Any] = [self.links[links["table"]]]  # what observe() segments as surfaces
        for i, s in enumerate(x for x in task.surfaces if x.kind != "table"):
            top, legs = self._add_box_surface(s)
            groups[s.name] = [top] + ([legs] if legs is not None else [])
            label = _SURFACE_LABEL0 + i
            self.labels[top.entity.per_scene_id] = label
            self.surface_bodies.append(top)
            self.surface_labels[s.name] = [label]
        if not kinematic:
            material = self._material(FLOOR_FRICTION)
            floor = self.scene.add_ground(0.0, render=self.render, material=material)
            comp = floor.find_component_by_type(px.PhysxRigidStaticComponent)
            groups["floor"] = [comp]
            self.colors[floor.per_scene_id] = _COLORS["floor"]

        # ---------------------------------------------------------------- object
        self.object = self._add_object(task, object_parts)
        groups["object"] = [self.object]
        self.labels[self.object.entity.per_scene_id] = _OBJECT_LABEL
        self.colors[self.object.entity.per_scene_id] = tuple(task.object.color[:3])
        self.entities = groups
        self.name_of: dict[int, str] = {}
        for name, comps in groups.items():
            for comp in comps:
                self.name_of[comp.entity.per_scene_id] = name
        for arm in ARM_NAMES:  # the tip frames (no geometry) belong to the palms
            self.name_of[self.links[links["tip"][arm]].entity.per_scene_id] = f"palm_{arm}"
        for link in self.robot.get_links():  # anything else: the body
            self.name_of.setdefault(link.entity.per_scene_id, "robot_body")
        self.pinocchio = self.robot.create_pinocchio_model() if kinematic else None

    # ------------------------------------------------------------------ building

    def _material(self, friction: float, is_object: bool = False):
        """A PhysX material with ``friction`` as pybullet's lateral friction (see
        :func:`_pair_friction`): the object's own material, or anything else's."""
        mu = _pair_friction(friction, self._mu_object, is_object)
        return self._px.PhysxMaterial(mu, mu, RESTITUTION)

    def _set_friction(self, link, friction: float) -> None:
        for shape in link.get_collision_shapes():
            shape.set_physical_material(self._material(friction))

    def _finish_shapes(self, comp, static: bool) -> None:
        g2 = _QUERY_STATIC_BIT if self.kinematic and static else 0
        for shape in comp.get_collision_shapes():
            shape.set_collision_groups([1, 1, g2, 0])
            shape.set_contact_offset(self._contact_offset)
            shape.set_rest_offset(0.0)

    def _add_box_surface(self, s: Any):
        T_top, half, leg_boxes = box_surface_geometry(s)
        sapien, _ = _sapien()
        mat = self._material(s.friction)
        b = self.scene.create_actor_builder()
        b.add_box_collision(sapien.Pose([0, 0, -half[2]]), half, material=mat)
        if self.render:
            b.add_box_visual(sapien.Pose([0, 0, -half[2]]), half, material=list(_COLORS["surface"]) + [1.0])
        b.set_initial_pose(_pose(T_top))
        top = b.build_static(name=s.name).find_component_by_type(self._px.PhysxRigidStaticComponent)
        self._finish_shapes(top, static=True)
        self.colors[top.entity.per_scene_id] = _COLORS["surface"]
        legs = None
        if leg_boxes:
            b = self.scene.create_actor_builder()
            for offset, he in leg_boxes:
                b.add_box_collision(sapien.Pose(offset), he, material=mat)
                if self.render:
                    b.add_box_visual(sapien.Pose(offset), he, material=[0.4, 0.3, 0.22, 1.0])
            b.set_initial_pose(_pose(T_top))
            legs = b.build_static(name=f"{s.name}_legs").find_component_by_type(self._px.PhysxRigidStaticComponent)
            self._finish_shapes(legs, static=True)
            self.colors[legs.entity.per_scene_id] = _COLORS["surface"]
        return top, legs

    def _add_object(self, task: Any, parts: list[np.ndarray] | None):
        """The task's object at its start pose: a dynamic body (physics) of the task's mass,
        its density spread uniformly over the collision shapes, or a kinematic one (query)."""
        sapien, px = _sapien()
        spec, shape = task.object, task.object.shape
        mat = self._material(spec.friction, is_object=True)
        color = list(spec.color)
        b = self.scene.create_actor_builder()
        if isinstance(shape, Cuboid):
            he = [v / 2 for v in shape.size]
            volume = float(np.prod(shape.size))
            shapes = [("box", he)]
        elif isinstance(shape, Cylinder):
            volume = math.pi * shape.radius ** 2 * shape.height
            shapes = [("cylinder", None)]
        elif isinstance(shape, (Bottle, MeshShape)):
            import trimesh

            hulls = [trimesh.convex.convex_hull(v) for v in parts] if parts else [spec.mesh.convex_hull]
            volume = float(sum(h.volume for h in hulls))
            shapes = []
            for k, h in enumerate(hulls):  # the builder takes convex meshes from files
                path = self._tmpdir / f"object_{self.serial}_hull_{k}.obj"
                h.export(str(path))
                shapes.append(("convex", str(path)))
        else:
            raise RpoError(f"object.shape: the sapien backend cannot build {type(shape).__name__}")
        density = spec.mass / max(volume, 1e-9)
        # SAPIEN's cylinder lies along its x axis; the task's along z.
        along_z = sapien.Pose(q=[math.sqrt(0.5), 0.0, -math.sqrt(0.5), 0.0])
        for kind, data in shapes:
            if kind == "box":
                b.add_box_collision(sapien.Pose(), data, material=mat, density=density)
                if self.render:
                    b.add_box_visual(sapien.Pose(), data, material=color)
            elif kind == "cylinder":
                b.add_cylinder_collision(along_z, shape.radius, shape.height / 2, material=mat, density=density)
                if self.render:
                    b.add_cylinder_visual(along_z, shape.radius, shape.height / 2, material=color)
            else:
                b.add_convex_collision_from_file(data, sapien.Pose(), material=mat, density=density)
        if self.render and shapes[0][0] == "convex":
            path = self._tmpdir / f"object_{self.serial}_visual.obj"
            spec.mesh.export(str(path))
            b.add_visual_from_file(str(path), sapien.Pose(), material=sapien.render.RenderMaterial(base_color=color))
        b.set_initial_pose(_pose(task.start_pose()))
        b.set_physx_body_type("kinematic" if self.kinematic else "dynamic")
        entity = b.build(name="object")
        comp = entity.find_component_by_type(px.PhysxRigidDynamicComponent)
        if len(comp.get_collision_shapes()) != len(shapes):
            raise RpoError("object.shape: PhysX could not cook the object's convex collision shapes")
        self._finish_shapes(comp, static=True)
        if not self.kinematic:
            comp.set_solver_position_iterations(SOLVER_ITERATIONS[0])
            comp.set_solver_velocity_iterations(SOLVER_ITERATIONS[1])
        return comp

    # ------------------------------------------------------------------ state

    def object_pose(self) -> np.ndarray:
        """World pose of the object's body frame (its mesh frame)."""
        return _matrix(self.object.entity_pose)

    def set_object_pose(self, T: np.ndarray) -> None:
        self.object.set_entity_pose(_pose(T))
        if not self.kinematic:
            self.object.set_linear_velocity([0.0, 0.0, 0.0])
            self.object.set_angular_velocity([0.0, 0.0, 0.0])

    def qpos(self) -> np.ndarray:
        return np.asarray(self.robot.get_qpos(), float)

    def set_qpos(self, q_full: np.ndarray) -> None:
        self.robot.set_qpos(np.asarray(q_full, np.float32))
        self.robot.set_qvel(np.zeros(self.dof, np.float32))

    def contacts(self) -> list:
        return self.scene.get_contacts()

