"""The SAPIEN 3 simulator backend (PhysX 5 on the CPU): physics, cameras, kinematics, collisions.

Install with ``pip install 'rpo[sapien]'``; select it with ``backend: sapien`` in a task or
``--set backend=sapien``. Registering the plugin does not import SAPIEN: the import happens
when a backend is made, and a missing SAPIEN is a clear :class:`BackendUnavailable`.

Like the pybullet backend, every backend holds two SAPIEN scenes, each with its own
``PhysxCpuSystem``:

* the **physics scene** holds the robot as a fixed-base articulation (the palm and gel
  compliance joints are prismatic joints with weak PD drives towards 0, as in the robot
  description), the surfaces, a ground plane and the dynamic object. The arm joints are
  driven by PhysX joint position drives (stiffness, damping, force limit) with
  feed-forward velocity targets; the arm links are gravity compensated (``disable_gravity``),
  as the real YuMi's controller does, while the palms hang on their passive joints. The object moves only through contact. Friction is
  PhysX's patch friction. Every contact pair gets the friction pybullet gives it, the
  product of the two coefficients (the task's, the robot facts' gel and table values, 0.5
  for the other robot links and the floor): PhysX combines the two materials of a pair by
  their average (SAPIEN 3.0 does not expose PhysX's combine modes), so the object's
  material has friction 0 and every other material twice the object's coefficient times
  its own (:func:`_pair_friction`), whose average is exactly the product. Pairs without
  the object (the palms on the table, say) get the object's coefficient times the sum of
  theirs instead of their product (for the default object friction 0.5: their average);
* the **query scene** holds a kinematic twin (palm joints fixed at 0), the surfaces and a
  kinematic copy of the object. :class:`SapienRobot` answers collision queries there by
  setting the twin's joint positions and letting PhysX generate contacts (one zero-gravity
  step; the reported contacts are those of the poses just set), so queries never disturb
  the physics scene. FK is SAPIEN's Pinocchio model of the twin; IK, path checks and OMPL
  transit planning are the shared :class:`~rpo_plugins.backends._common.ChainRobot`'s.

Self-collision filtering follows the robot facts (``self_collision`` in ``yumi_palms.yaml``)
through PhysX collision groups: links of one arm at most ``skip_chain_distance`` joints
apart share a bit of group word 2 (and word 3 is 0 everywhere), as do the ``skip_pairs``.

**Cameras.** The four RGB-D cameras of :func:`rpo_framework.perception.default_cameras`
(same poses, resolution and field of view as pybullet's) give metric depth and
segmentation images that :func:`rpo_framework.perception.make_observation` turns into the
same clouds with the same noise model. Where SAPIEN finds a rendering device they are
rendered by SAPIEN's renderer ("Position" and "Segmentation" pictures); where it finds
none (no Vulkan device, as on CPU-only machines) every pixel's ray through its centre is
cast with PhysX (``physx_system.raycast``) against the collision geometry. Pixels that no
part of the observation can use are skipped (the result is the same as casting them all):
only those inside the projected bounding box of the object, and inside the projected
bounding boxes of the surfaces the every-``stride``-th rows and columns that the surface
clouds sample.
Visual shapes are only created when a render system exists. ``render()`` ray casts a
shaded overview picture in the same way when there is no renderer.

Collision names are those of the pybullet backend: ``arm_left``/``arm_right`` (links 1-7),
``palm_left``/``palm_right`` (palm body and gel pad), ``robot_body``, ``object``, each
surface's name (the robot's own table link is the surface of ``kind: table``) and, in the
physics scene, ``floor``.

Beyond the :class:`~rpo_framework.interfaces.Robot` interface, :class:`SapienRobot` offers
the pybullet robot's extras: ``ik(..., restarts=, avoid_collisions=, q_other=, allow=,
check_object=)``, ``plan_transit(..., allow=, seed=, simplify=)``, ``jacobian(arm, q_arm)``,
``compliance_travel(arm)``, ``link_pose(link, q)`` and ``object_at(T)``.

Settings (``task.backend_settings``): ``time_step`` (s, default 1/240), ``cameras``
(``auto``: the renderer when there is one, else ray casts; ``raycast``; ``render``) and
``gui`` (``rpo run --gui``: SAPIEN's viewer on the physics scene, execution paced to real
time, each step's planned clouds and palm contact frames drawn; refused at once without a
display or a rendering device).
"""

from __future__ import annotations

import functools
import itertools
import math
import re
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from rpo_framework import hookimpl
from rpo_framework.errors import BackendUnavailable, RpoError
from rpo_framework.geometry import invert, make_transform, pose_error
from rpo_framework.interfaces import ExecutionResult, JointTrajectory, Observation
from rpo_framework.perception import CameraFrame, default_cameras, make_observation, report_camera, robot_config
from rpo_framework.scene import Bottle, Cuboid, Cylinder, MeshShape

from ._common import (
    SceneBackend,
    ARM_NAMES,
    COLLISION_TOLERANCE,
    SETTLE_ANG,
    SETTLE_LIMIT_S,
    SETTLE_LIN,
    SETTLE_MAX_S,
    SETTLE_MIN_S,
    SETTLE_TOL,
    TRACK_TOL,
    ChainRobot,
    absolute_mesh_paths,
    box_surface_geometry,
    check_trajectory,
    execution_targets,
    kinematic_urdf,
    robot_pair,
    urdf_text,
)
from ._gui import HINT as GUI_HINT, RealTimePacer, display_problem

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


@hookimpl
def rpo_register_backends():
    return [SapienBackend]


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
            from .pybullet_backend import _quiet_stdout, pb

            out = tmp / "object_vhacd.obj"
            try:
                with _quiet_stdout():
                    pb.vhacd(str(src), str(out), str(tmp / "vhacd.log"), resolution=100000, maxNumVerticesPerCH=64)
            except Exception as exc:  # pybullet raises its own error type for VHACD failures
                warnings.warn(f"convex decomposition failed ({exc}); using the convex hull")
                return None
        if not out.is_file() or out.stat().st_size == 0:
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


# --------------------------------------------------------------------------------- robot


class SapienRobot(ChainRobot):
    """Kinematics and collision queries, answered in the backend's query scene.

    FK is SAPIEN's Pinocchio model of the kinematic twin (palm joints at 0); collisions are
    the PhysX contacts of the twin at the queried configuration. Every query leaves the
    physics scene untouched.
    """

    def __init__(self, backend: "SapienBackend"):
        w = backend._kin
        limits = np.array([j.get_limits()[0] for j in w.arm_joints], float)
        super().__init__(backend, limits[:, 0], limits[:, 1])
        self._w: _Scene = w
        self._q_full = np.zeros(w.dof, np.float32)
        self._object_synced: bytes | None = None

    def _pin_pose(self, link_index: int, q_full: np.ndarray) -> np.ndarray:
        pm = self._w.pinocchio
        pm.compute_forward_kinematics(np.asarray(q_full, float))
        return _matrix(pm.get_link_pose(link_index))

    def fk(self, arm: str, q_arm: np.ndarray) -> np.ndarray:
        """World pose (4x4) of ``yumi_tip_<arm>`` at the arm's joint values (palm joint at 0)."""
        self._check_arm(arm)
        q = self._home.copy()
        q[self.arm_slice(arm)] = np.asarray(q_arm, float).reshape(7)
        full = np.zeros(self._w.dof)
        full[self._w.arm_dof] = q
        return self._pin_pose(self._w.tip_index[arm], full)

    def link_pose(self, link: str, q: np.ndarray) -> np.ndarray:
        """World pose of any URDF link (e.g. ``yumi_link_7_r``) at the configuration ``q`` (14,)."""
        q = self._check_q(q)
        full = np.zeros(self._w.dof)
        full[self._w.arm_dof] = q
        return self._pin_pose(self._w.link_index[link], full)

    def compliance_travel(self, arm: str) -> float:
        """How far (m) the palm gives way along its normal before it is rigid: the summed
        travel of its palm and gel compliance joints."""
        self._check_arm(arm)
        w = self._backend._phys
        total = 0.0
        for name in robot_config()["compliance"]["joints"][arm]:
            lo, hi = w.joints[name].get_limits()[0]
            total += float(hi - lo)
        return total

    # ------------------------------------------------------------------ collisions

    def _set_q(self, q: np.ndarray) -> None:
        q = self._check_q(q)
        self._q_full[self._w.arm_dof] = q
        self._w.set_qpos(self._q_full)

    def _sync_object(self) -> None:
        T = self._object_override if self._object_override is not None else self._backend._phys.object_pose()
        key = T.tobytes()
        if key != self._object_synced:
            self._w.set_object_pose(T)
            self._object_synced = key

    def _contacts(self, allowed: frozenset, check_object: bool, first_only: bool) -> list[tuple[str, str]]:
        w = self._w
        w.scene.step()  # contact generation at the poses just set (nothing is integrated after)
        found: list[tuple[str, str]] = []
        name_of = w.name_of
        for c in w.contacts():
            if min(p.separation for p in c.points) >= -COLLISION_TOLERANCE:
                continue
            b0, b1 = c.bodies
            pair = robot_pair(name_of.get(b0.entity.per_scene_id), name_of.get(b1.entity.per_scene_id),
                              allowed, check_object)
            if pair is None:
                continue
            found.append(pair)
            if first_only:
                break
        return found


# ------------------------------------------------------------------------------- backend


@dataclass
class _Snapshot:
    """A packed PhysX state (bodies and articulation) and the joint targets held."""

    state: bytes
    targets: np.ndarray
    owner: int  # id() of the backend that made it
    world: int  # serial of its physics scene


class SapienBackend(SceneBackend):
    """SAPIEN 3 physics, cameras and robot queries for one task (see the module notes)."""

    name = "sapien"
    _SETTINGS = ("time_step", "cameras", "gui")

    def __init__(self, time_step: float = 1.0 / 240.0, cameras: str = "auto", gui: bool = False, **unknown: Any):
        if unknown:
            raise RpoError("backend_settings: unknown settings for the sapien backend",
                           [f"backend_settings.{k}: unknown setting (known: {', '.join(self._SETTINGS)})"
                            for k in sorted(unknown)])
        if not (isinstance(time_step, (int, float)) and 1e-4 <= float(time_step) <= 0.05):
            raise RpoError("backend_settings.time_step: expected a number of seconds in [0.0001, 0.05]")
        if cameras not in ("auto", "raycast", "render"):
            raise RpoError("backend_settings.cameras: expected 'auto', 'raycast' or 'render'")
        _sapien()  # BackendUnavailable with the install hint when SAPIEN is missing
        if cameras == "render" and not render_available():
            raise BackendUnavailable("backend_settings.cameras: render: SAPIEN finds no rendering device here "
                                     "(use 'auto' or 'raycast')")
        if gui:  # before anything is built
            problem = display_problem() or (None if render_available() else
                                            "SAPIEN finds no rendering device here (its viewer needs a Vulkan GPU)")
            if problem:
                raise BackendUnavailable(f"the SAPIEN viewer (--gui, backend_settings.gui) cannot open: {problem}; "
                                         f"{GUI_HINT}")
        self.gui = bool(gui)
        self._viewer: Any = None
        self._drawn: tuple[list[Any], list[Any]] = ([], [])
        self.time_step = float(time_step)
        self.use_renderer = cameras == "render" or (cameras == "auto" and render_available())
        self._task = None
        self._phys: _Scene | None = None
        self._kin: _Scene | None = None
        self._robot: SapienRobot | None = None
        self._start: _Snapshot | None = None
        self._targets = np.zeros(14)
        self._obs_rng = np.random.default_rng(0)
        self._plan_rng = np.random.default_rng(0)
        self._rays: dict[Any, tuple] = {}
        self._cameras: dict[Any, Any] = {}
        cfg = robot_config()
        self._arm_force = float(cfg["arm_control"]["max_force"])
        comp = cfg["compliance"]
        self._comp_force = float(comp["max_force_N"])

    @property
    def task(self) -> Any:
        return self._task

    # ------------------------------------------------------------------ scene

    def build_scene(self, task: Any) -> None:
        """Create the robot (home), the task's surfaces and object, let the object settle,
        and remember that state as the scene's start (:meth:`reset`)."""
        self.close()
        self._task = task
        shape = task.object.shape
        parts = None
        if isinstance(shape, MeshShape) and shape.collision == "decomposed":
            parts = _decompose(task.object.mesh)
            if parts is None:
                warnings.warn(f"convex decomposition of {shape.file} produced nothing; using its convex hull")
        with tempfile.TemporaryDirectory(prefix="rpo_sapien_") as tmpdir:
            tmp = Path(tmpdir)
            self._phys = _Scene(task, kinematic=False, time_step=self.time_step, tmpdir=tmp, object_parts=parts,
                                render=self.use_renderer or self.gui)
            self._kin = _Scene(task, kinematic=True, time_step=self.time_step, tmpdir=tmp, object_parts=parts,
                               render=False)
        self._robot = SapienRobot(self)
        if self.gui:
            self._open_viewer()
        self._init_drives()
        self.set_robot_configuration(self._robot.home())
        self._settle()
        self._start = self.snapshot()
        self.reset(task.planner.seed)

    def _init_drives(self) -> None:
        w = self._phys
        for j in w.arm_joints:
            j.set_drive_property(ARM_STIFFNESS, ARM_DAMPING, self._arm_force, "force")
        # Palm compliance: a drive towards 0 limited to the facts' maximum force, stiff
        # enough to reach that force within COMPLIANCE_SATURATION (as pybullet's position
        # motor does), critically damped for the moving link's mass.
        for arm in ARM_NAMES:
            for name in robot_config()["compliance"]["joints"][arm]:
                j = w.joints[name]
                lo, hi = j.get_limits()[0]
                k = self._comp_force / min(COMPLIANCE_SATURATION, max(float(hi - lo), 1e-6))
                m = float(j.get_child_link().mass)
                j.set_drive_property(k, 2.0 * math.sqrt(k * m), self._comp_force, "force")
                j.set_drive_target(0.0)
                j.set_drive_velocity_target(0.0)

    def _command(self, q: Sequence[float], qd: Sequence[float] | None = None) -> None:
        joints = self._phys.arm_joints
        if qd is None:
            for j, v in zip(joints, q):
                j.set_drive_target(float(v))
                j.set_drive_velocity_target(0.0)
        else:
            for j, v, dv in zip(joints, q, qd):
                j.set_drive_target(float(v))
                j.set_drive_velocity_target(float(dv))

    def _settle(self) -> None:
        w = self._phys
        steps_min = int(round(SETTLE_MIN_S / self.time_step))
        steps_max = int(round(SETTLE_LIMIT_S / self.time_step))
        for k in range(steps_max):
            w.scene.step()
            if k >= steps_min:
                if (np.linalg.norm(w.object.get_linear_velocity()) < SETTLE_LIN
                        and np.linalg.norm(w.object.get_angular_velocity()) < SETTLE_ANG):
                    break

    # ------------------------------------------------------------------ state

    def robot_configuration(self) -> np.ndarray:
        w = self._require()
        return w.qpos()[w.arm_dof]

    def set_robot_configuration(self, q: np.ndarray) -> None:
        """Teleport the arms to ``q`` (14,) at rest, palms relaxed, and hold ``q``."""
        w = self._require()
        q = np.asarray(q, float).reshape(14)
        full = np.zeros(w.dof)
        full[w.arm_dof] = q
        w.set_qpos(full)
        self._targets = q.copy()
        self._command(q)

    def snapshot(self) -> _Snapshot:
        """The full PhysX state (``PhysxCpuSystem.pack``) plus the joint targets being held."""
        w = self._require()
        return _Snapshot(w.system.pack(), self._targets.copy(), id(self), w.serial)

    def restore(self, snapshot: _Snapshot) -> None:
        w = self._require()
        if not isinstance(snapshot, _Snapshot) or snapshot.owner != id(self) or snapshot.world != w.serial:
            raise ValueError("restore() needs a snapshot taken by this backend since its last build_scene()")
        w.system.unpack(snapshot.state)
        self._targets = snapshot.targets.copy()
        self._command(self._targets)

    # ------------------------------------------------------------------ physics

    def _open_viewer(self) -> None:
        from sapien.utils import Viewer

        try:
            self._viewer = Viewer()
            self._viewer.set_scene(self._phys.scene)
            self._viewer.set_camera_xyz(1.3, 0.0, 0.75)  # in front of the robot, looking back at the table
            self._viewer.set_camera_rpy(0.0, -0.63, math.pi)
        except Exception as exc:  # no window after all (a display that cannot be reached, a driver)
            self.close()
            raise BackendUnavailable(f"the SAPIEN viewer (--gui, backend_settings.gui) cannot open: {exc}; "
                                     f"{GUI_HINT}") from None

    def _pacer(self) -> Callable[[], None]:
        """What to call after each physics step of an execution: with the viewer, wait for
        the wall clock (real time) and redraw it; otherwise nothing."""
        return RealTimePacer(self.time_step, redraw=self._redraw).tick if self._viewer else (lambda: None)

    def _redraw(self) -> None:
        """Redraw the viewer unless its window was closed (the run then goes on without it)."""
        if self._viewer is not None and not self._viewer.closed:
            self._viewer.render()

    def step(self, seconds: float) -> None:
        """Simulate ``seconds`` holding the current joint targets (in real time in the viewer)."""
        w = self._require()
        pace = self._pacer()
        listen = self.physics_listener
        for _ in range(int(round(max(0.0, seconds) / self.time_step))):
            w.scene.step()
            pace()
            if listen is not None:
                listen(self.time_step)

    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        """Track ``trajectory`` with the joint position drives at the physics rate.

        As the pybullet backend: waypoints interpolated linearly (targets and feed-forward
        velocities at every physics step), a straight approach when the trajectory does
        not start at the current configuration, then the final target held until the
        joints are within ``SETTLE_TOL`` (at most ``SETTLE_MAX_S``). The object moves only
        through contact. ``ok`` is false when the arms end more than ``TRACK_TOL`` rad off.
        With the viewer the steps are paced to real time.
        """
        w = self._require()
        q, dt = check_trajectory(trajectory)
        before = self.object_pose()
        targets, vel, q = execution_targets(q, dt, self.robot_configuration(), self.time_step)
        n = len(targets)
        step = w.scene.step
        pace = self._pacer()
        listen, h = self.physics_listener, self.time_step
        for k in range(n):
            self._command(targets[k], vel[k])
            step()
            pace()
            if listen is not None:
                listen(h)
        self._targets = q[-1].copy()
        self._command(self._targets)
        err = float(np.max(np.abs(self.robot_configuration() - self._targets)))
        err_end_of_motion = err
        for _ in range(int(round(SETTLE_MAX_S / self.time_step))):
            if err < SETTLE_TOL:
                break
            step()
            pace()
            if listen is not None:
                listen(h)
            err = float(np.max(np.abs(self.robot_configuration() - self._targets)))
        after = self.object_pose()
        ok = err < TRACK_TOL and bool(np.all(np.isfinite(after)))
        achieved = after @ invert(before)
        cm, deg = pose_error(before, after)
        return ExecutionResult(
            ok=ok, object_pose_before=before, object_pose_after=after, achieved_T_o=achieved,
            reason="" if ok else f"the arms ended {err:.3f} rad from the final waypoint",
            info={"final_joint_error": err, "joint_error_at_end_of_motion": err_end_of_motion,
                  "duration_s": n * self.time_step, "object_moved_cm": cm, "object_rotated_deg": deg,
                  "label": trajectory.label})

    def contacts(self, a: str, b: str) -> int:
        """Contact points (touching or penetrating, within 1 mm) between entities ``a`` and
        ``b`` after the last physics step; names as in :meth:`SapienRobot.in_collision`."""
        w = self._require()
        for n in (a, b):
            if n not in w.entities:
                raise RpoError(f"unknown body name {n!r}; names: {', '.join(sorted(w.entities))}")
        name_of = w.name_of
        count = 0
        for c in w.contacts():
            b0, b1 = c.bodies
            na, nb = name_of.get(b0.entity.per_scene_id), name_of.get(b1.entity.per_scene_id)
            if {na, nb} == {a, b} or (a == b and na == nb == a):
                count += sum(1 for p in c.points if p.separation <= CONTACT_COUNT_DISTANCE)
        return count

    # ------------------------------------------------------------------ cameras

    def _camera_rays(self, cam) -> tuple:
        """Unit ray directions through every pixel centre (H*W, 3), each ray's cosine to the
        optical axis (metric depth = hit distance x cosine) and the camera's eye."""
        key = (cam.name, cam.eye, cam.target, cam.width, cam.height, cam.fov_deg)
        if key not in self._rays:
            K, T = cam.intrinsics, cam.pose
            v, u = np.mgrid[0:cam.height, 0:cam.width]
            x = (u.ravel() + 0.5 - K[0, 2]) / K[0, 0]
            y = -(v.ravel() + 0.5 - K[1, 2]) / K[1, 1]
            d_cam = np.stack([x, y, -np.ones_like(x)], axis=1)
            norm = np.linalg.norm(d_cam, axis=1)
            d_world = (d_cam / norm[:, None]) @ T[:3, :3].T
            self._rays[key] = (d_world.astype(np.float32), 1.0 / norm, np.asarray(cam.eye, np.float32))
            if len(self._rays) > 16:
                self._rays.pop(next(iter(self._rays)))
        return self._rays[key]

    @staticmethod
    def _box_px(cam, comp, margin: int = 2) -> tuple[int, int, int, int] | None:
        """Pixel rectangle (u0, u1, v0, v1) covering the projection of a body's bounding box."""
        lo, hi = np.asarray(comp.compute_global_aabb_tight(), float)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        V = cam.view_matrix
        pc = corners @ V[:3, :3].T + V[:3, 3]
        if np.any(pc[:, 2] >= -cam.znear):  # a corner behind the camera: the whole image
            return 0, cam.width, 0, cam.height
        K = cam.intrinsics
        u = K[0, 0] * pc[:, 0] / -pc[:, 2] + K[0, 2]
        v = -K[1, 1] * pc[:, 1] / -pc[:, 2] + K[1, 2]
        u0, u1 = int(max(0, math.floor(u.min()) - margin)), int(min(cam.width, math.ceil(u.max()) + margin))
        v0, v1 = int(max(0, math.floor(v.min()) - margin)), int(min(cam.height, math.ceil(v.max()) + margin))
        if u0 >= u1 or v0 >= v1:
            return None
        return u0, u1, v0, v1

    def _raycast(self, cam, pixels: np.ndarray, want_normals: bool = False):
        """Cast the rays of ``pixels`` (flat indices): hit distances along the optical axis
        (``inf`` where nothing is hit), hit entity ids (-1) and, on request, normals."""
        w = self._phys
        dirs, cosine, eye = self._camera_rays(cam)
        cast = w.system.raycast
        far = float(cam.zfar) * 2.0
        inf = math.inf
        dist: list[float] = []
        comps: list[Any] = []
        normals: list[Any] = []
        for d in list(dirs[pixels]):  # one PhysX scene query per pixel
            hit = cast(eye, d, far)
            if hit is None:
                dist.append(inf)
                comps.append(None)
                if want_normals:
                    normals.append((0.0, 0.0, 0.0))
            else:
                dist.append(hit.distance)
                comps.append(hit.component)
                if want_normals:
                    normals.append(hit.normal)
        ids: dict[Any, int] = {None: -1}
        ent = np.fromiter((ids[c] if c in ids else ids.setdefault(c, c.entity.per_scene_id) for c in comps),
                          np.int64, len(comps))
        z = np.asarray(dist, float) * cosine[pixels]
        return z, ent, (np.asarray(normals, float).reshape(-1, 3) if want_normals else None)

    def _frame_raycast(self, cam, stride: int) -> CameraFrame:
        H, W = cam.height, cam.width
        w = self._phys
        grid = np.zeros((H, W), bool)
        grid[::stride, ::stride] = True
        sel = np.zeros((H, W), bool)
        for comp in w.surface_bodies:  # surfaces: the grid inside their projected boxes
            box = self._box_px(cam, comp)
            if box is not None:
                u0, u1, v0, v1 = box
                sel[v0:v1, u0:u1] = grid[v0:v1, u0:u1]
        box = self._box_px(cam, w.object)  # the object: every pixel of its projected box
        if box is not None:
            u0, u1, v0, v1 = box
            sel[v0:v1, u0:u1] = True
        pixels = np.flatnonzero(sel.ravel())
        z, ent, _ = self._raycast(cam, pixels)
        depth = np.full(H * W, float(cam.zfar))
        labels = np.zeros(H * W, np.int64)
        hit = np.isfinite(z) & (z < cam.zfar)
        depth[pixels[hit]] = z[hit]
        lut = self._phys.labels
        labels[pixels[hit]] = [lut.get(int(e), 0) for e in ent[hit]]
        return CameraFrame(cam, depth.reshape(H, W), labels.reshape(H, W), (0.5, 0.5),
                           info={"rays": int(len(pixels))})

    def _sapien_camera(self, cam):
        """A SAPIEN render camera for a camera model (made once per model)."""
        key = (cam.name, cam.eye, cam.target, cam.width, cam.height, cam.fov_deg)
        if key not in self._cameras:
            sapien, _ = _sapien()
            w = self._phys
            c = w.scene.add_camera(cam.name, cam.width, cam.height, math.radians(cam.fov_deg), cam.znear, cam.zfar)
            T = cam.pose  # OpenGL axes -> SAPIEN's camera frame (x forward, y left, z up)
            R = np.stack([-T[:3, 2], -T[:3, 0], T[:3, 1]], axis=1)
            c.entity.set_pose(sapien.Pose(make_transform(R, T[:3, 3]).astype(np.float32)))
            self._cameras[key] = c
        return self._cameras[key]

    def _frame_render(self, cam) -> CameraFrame:
        w = self._phys
        c = self._sapien_camera(cam)
        w.scene.update_render()
        c.take_picture()
        pos = np.asarray(c.get_picture("Position"), float)  # OpenGL camera space, w: depth buffer
        seg = np.asarray(c.get_picture("Segmentation"))[..., 1].astype(np.int64)  # entity ids
        depth = -pos[..., 2]
        depth[(pos[..., 3] >= 1.0) | ~(depth > 0)] = cam.zfar
        lut = w.labels
        labels = np.vectorize(lambda e: lut.get(int(e), 0), otypes=[np.int64])(seg)
        return CameraFrame(cam, depth, labels, (0.5, 0.5))

    def observe(self) -> Observation:
        """See the scene with the four cameras (task perception size and fov) and fuse the
        segmented object and surface clouds (:func:`rpo_framework.perception.make_observation`):
        SAPIEN's renderer where there is one, PhysX ray casts otherwise."""
        w = self._require()
        per = self._task.perception
        cams = default_cameras(per.width, per.height, per.fov_deg)
        # make_observation samples the surfaces every `stride`-th row and column
        stride = max(1, int(round(max(c.width for c in cams) / 320)))
        if self.use_renderer:
            frames = [self._frame_render(cam) for cam in cams]
        else:
            frames = [self._frame_raycast(cam, stride) for cam in cams]
        obs = make_observation(frames, [_OBJECT_LABEL], w.surface_labels, per.n_points, self._obs_rng, per.noise)
        obs.info["camera_source"] = "render" if self.use_renderer else "raycast"
        return obs

    def render(self, width: int = 640, height: int = 480) -> np.ndarray | None:
        """RGB picture (H, W, 3) uint8 from the overview camera: SAPIEN's renderer, or a
        ray-cast picture shaded by the surface normals when there is none."""
        w = self._require()
        cam = report_camera().resized(width, height)
        if self.use_renderer:
            c = self._sapien_camera(cam)
            w.scene.update_render()
            c.take_picture()
            rgba = np.asarray(c.get_picture("Color"), float)
            return (np.clip(rgba[..., :3], 0, 1) * 255).astype(np.uint8)
        pixels = np.arange(width * height)
        z, ent, normals = self._raycast(cam, pixels, want_normals=True)
        img = np.tile(_SKY, (width * height, 1))
        hit = np.isfinite(z)
        colors = np.array([w.colors.get(int(e), _COLORS["robot"]) for e in ent[hit]]).reshape(-1, 3)
        shade = 0.35 + 0.65 * np.clip(np.abs(normals[hit] @ _LIGHT), 0.0, 1.0)
        img[hit] = colors * shade[:, None]
        return (np.clip(img, 0, 1) * 255).astype(np.uint8).reshape(height, width, 3)

    def draw(self, points: Sequence[tuple[np.ndarray, Sequence[float]]] = (), frames: Sequence[np.ndarray] = ()) -> None:
        """Points and coordinate frames in the viewer, replacing those drawn before (see
        ``Backend.draw``); nothing without the viewer."""
        v = self._viewer
        if v is None or v.closed:
            return
        clouds, axes = self._drawn
        for item in clouds:
            v.remove_3d_point_list(item)
        for item in axes:
            v.remove_coordinate_frame(item)
        clouds = [v.add_3d_point_list(np.asarray(pts, np.float32).reshape(-1, 3), np.asarray(rgb, np.float32))
                  for pts, rgb in points if len(pts)]
        axes = [v.add_coordinate_frame(_pose(T), length=0.05, radius=0.003) for T in frames]
        self._drawn = (clouds, axes)
        self._redraw()

    def video_frame(self, width: int, height: int) -> np.ndarray | None:
        """A frame of the run's video: SAPIEN's renderer; ``None`` without a render device
        (a ray-cast picture takes 0.1-0.7 s, far too slow to film; see ``no_video_reason``)."""
        self._require()
        return self.render(width, height) if self.use_renderer else None

    @property
    def no_video_reason(self) -> str:
        return "" if self.use_renderer else ("SAPIEN finds no render device here and ray casting a picture takes "
                                             "0.1-0.7 s, too slow to film")

    # ------------------------------------------------------------------ teardown

    def close(self) -> None:
        """Drop both scenes and the viewer (the backend can build a scene again)."""
        if getattr(self, "_viewer", None) is not None:
            self._viewer.close()
        self._viewer, self._drawn = None, ([], [])
        self._phys = self._kin = self._robot = self._start = None
        self._cameras = {}
