"""The pybullet backend's worlds: one pybullet client holding a task's scene (:class:`_World`).

A backend has two (:mod:`~rpo_plugins.backends.pybullet_backend`): the physics world, with
the robot's palm compliance joints active, and the query world, a kinematics-only twin
(palm joints fixed at 0, no visual shapes, never stepped). Both are ``DIRECT`` clients (the
physics one ``GUI`` on request), never pybullet's global default client.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from rpo_framework.errors import BackendUnavailable, RpoError
from rpo_framework.geometry import make_transform, matrix_to_quat
from rpo_framework.robot import absolute_mesh_paths, kinematic_urdf, robot_config, urdf_text
from rpo_framework.scene import Bottle, Cuboid, Cylinder, MeshShape

from ._common import ARM_NAMES, box_surface_geometry, object_com
from ._vhacd import import_pybullet

pb = import_pybullet()


def _pose_to_pb(T: np.ndarray) -> tuple[list[float], list[float]]:
    T = np.asarray(T, float)
    return T[:3, 3].tolist(), matrix_to_quat(T[:3, :3]).tolist()


def _pb_to_pose(pos, orn) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.reshape(pb.getMatrixFromQuaternion(orn), (3, 3))
    T[:3, 3] = pos
    return T



#: Open pybullet clients of this module: client id -> serial of the _World using it.
#: pybullet reuses client ids after a disconnect, so late finalizers check the serial.
_LIVE_WORLDS: dict[int, int] = {}
_WORLD_SERIAL = itertools.count(1)


@dataclass
class _Entity:
    """A named collision/segmentation entity: (body, link) pairs in one client."""

    name: str
    parts: list[tuple[int, int]]


class _World:
    """One pybullet client holding the scene of a task.

    A ``kinematic`` world (the query world) loads the robot with its palm joints fixed,
    creates no visual shapes and is never stepped; its object copy is teleported to the
    physics world's object pose before each query.
    """

    def __init__(self, task: Any, kinematic: bool, gui: bool, time_step: float, tmpdir: Path,
                 object_file: Path | None):
        self.kinematic = kinematic
        mode = pb.GUI if (gui and not kinematic) else pb.DIRECT
        self.cid = pb.connect(mode)
        if self.cid < 0:
            raise BackendUnavailable("pybullet: cannot connect to a physics server"
                                     + (" (a GUI is already open in this process?)" if mode == pb.GUI else ""))
        self.serial = next(_WORLD_SERIAL)
        _LIVE_WORLDS[self.cid] = self.serial
        c = self.cid
        if mode == pb.GUI:  # the window: no side panels, looking at the front of the table
            pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=c)
            pb.resetDebugVisualizerCamera(cameraDistance=1.1, cameraYaw=90, cameraPitch=-35,
                                          cameraTargetPosition=[0.4, 0.0, 0.1], physicsClientId=c)
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=time_step, deterministicOverlappingPairs=1, physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        cfg = robot_config()

        # ---------------------------------------------------------------- robot
        text = urdf_text()
        urdf = tmpdir / ("yumi_palms_kinematic.urdf" if kinematic else "yumi_palms.urdf")
        urdf.write_text(absolute_mesh_paths(kinematic_urdf(text) if kinematic else text))
        # Each arm link's and body slab's mesh is loaded as one convex hull (pybullet's default
        # for a URDF mesh collision: no VHACD, no concave trimesh; GJK/EPA contacts, with
        # bullet's 1 mm hull margin on top of the meshes' padding). URDF_INITIALIZE_SAT_FEATURES
        # is left out: it made the collision query 1.5x and execution 1.6x slower.
        self.robot = pb.loadURDF(str(urdf), [0, 0, 0], [0, 0, 0, 1], useFixedBase=True,
                                 flags=pb.URDF_USE_SELF_COLLISION, physicsClientId=c)
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {"world": -1}
        self.limits: dict[int, tuple[float, float]] = {}
        movable = []
        for j in range(pb.getNumJoints(self.robot, physicsClientId=c)):
            info = pb.getJointInfo(self.robot, j, physicsClientId=c)
            self.joint_index[info[1].decode()] = j
            self.link_index[info[12].decode()] = j
            self.limits[j] = (info[8], info[9])
            if info[2] != pb.JOINT_FIXED:
                movable.append(j)
        self.arm_joints = {arm: [self.joint_index[n] for n in cfg["arm_joint_order"][arm]] for arm in ARM_NAMES}
        self.all_arm_joints = self.arm_joints["left"] + self.arm_joints["right"]
        self.movable = movable
        self.tip_link = {arm: self.link_index[cfg["links"]["tip"][arm]] for arm in ARM_NAMES}
        self.compliance_joints = {arm: [self.joint_index[n] for n in cfg["compliance"]["joints"][arm]]
                                  for arm in ARM_NAMES} if not kinematic else {}
        self._filter_self_collisions(cfg)

        table_name = next((s.name for s in task.surfaces if s.kind == "table"), "table")
        self.table_link = self.link_index[cfg["links"]["table"]]
        links = cfg["links"]
        groups: dict[str, list[tuple[int, int]]] = {}
        for arm in ARM_NAMES:
            groups[f"arm_{arm}"] = [(self.robot, self.link_index[n]) for n in links["arm"][arm]]
            groups[f"palm_{arm}"] = [(self.robot, self.link_index[n]) for n in links["palm"][arm]]
        groups["robot_body"] = [(self.robot, -1)] + [(self.robot, self.link_index[n]) for n in links["body"]]
        groups[table_name] = [(self.robot, self.table_link)]

        # ---------------------------------------------------------------- surfaces
        self.surface_bodies: dict[str, list[int]] = {}  # name -> [top body, (legs body)]
        for s in task.surfaces:
            if s.kind == "table":
                pb.changeDynamics(self.robot, self.table_link, lateralFriction=s.friction, physicsClientId=c)
                continue
            bodies = self._add_box_surface(s)
            self.surface_bodies[s.name] = bodies
            groups[s.name] = [(b, -1) for b in bodies]
        if not any(s.kind == "table" for s in task.surfaces):
            pb.changeDynamics(self.robot, self.table_link, lateralFriction=cfg["table_lateral_friction"],
                              physicsClientId=c)
        for arm in ARM_NAMES:
            pb.changeDynamics(self.robot, self.link_index[links["gel"][arm]],
                              lateralFriction=cfg["gel_lateral_friction"], physicsClientId=c)

        if not kinematic:  # an invisible floor that catches what falls
            floor = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
            body = pb.createMultiBody(0.0, floor, -1, [0, 0, 0], physicsClientId=c)
            # The TinyRenderer draws a body without a visual shape by its collision shape (a
            # checkered plane to the horizon): transparent, it is skipped, which halves the
            # cost of a picture (observe() and the video frames; the clouds are the same).
            pb.changeVisualShape(body, -1, rgbaColor=[1.0, 1.0, 1.0, 0.0], physicsClientId=c)
            groups["floor"] = [(body, -1)]

        # ---------------------------------------------------------------- object
        self.object, self.object_com = self._add_object(task, object_file)
        groups["object"] = [(self.object, -1)]
        self.entities = {name: _Entity(name, parts) for name, parts in groups.items()}
        self.name_of: dict[tuple[int, int], str] = {}
        for ent in self.entities.values():
            for part in ent.parts:
                self.name_of[part] = ent.name
        for arm in ARM_NAMES:  # the tip frames (no geometry) belong to the palms
            self.name_of[(self.robot, self.tip_link[arm])] = f"palm_{arm}"
        for j in range(pb.getNumJoints(self.robot, physicsClientId=c)):  # anything else: the body
            self.name_of.setdefault((self.robot, j), "robot_body")
        if kinematic:
            # The query world never needs object-vs-surface contacts.
            for s_bodies in self.surface_bodies.values():
                for b in s_bodies:
                    pb.setCollisionFilterPair(self.object, b, -1, -1, 0, physicsClientId=c)
            pb.setCollisionFilterPair(self.object, self.robot, -1, self.table_link, 0, physicsClientId=c)

    # ------------------------------------------------------------------ building

    def _filter_self_collisions(self, cfg: dict) -> None:
        sc = cfg["self_collision"]
        links = cfg["links"]
        for arm in ARM_NAMES:
            chain = [self.link_index[n] for n in links["arm"][arm]] + [self.link_index[n] for n in links["palm"][arm]]
            for i in range(len(chain)):
                for k in range(i + 1, len(chain)):
                    if k - i <= sc["skip_chain_distance"]:
                        pb.setCollisionFilterPair(self.robot, self.robot, chain[i], chain[k], 0,
                                                  physicsClientId=self.cid)
        for a, b in sc["skip_pairs"]:
            pb.setCollisionFilterPair(self.robot, self.robot, self.link_index[a], self.link_index[b], 0,
                                      physicsClientId=self.cid)

    def _add_box_surface(self, s: Any) -> list[int]:
        c = self.cid
        T_top, half, leg_boxes = box_surface_geometry(s)
        top = T_top[:3, 3]
        quat = matrix_to_quat(T_top[:3, :3]).tolist()
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = -1 if self.kinematic else pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.55, 0.42, 0.3, 1.0], physicsClientId=c)
        body = pb.createMultiBody(0.0, col, vis, (top - [0, 0, half[2]]).tolist(), quat, physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=s.friction, physicsClientId=c)
        bodies = [body]
        if leg_boxes:
            offsets = [o for o, _ in leg_boxes]
            he = leg_boxes[0][1]
            cols = pb.createCollisionShapeArray([pb.GEOM_BOX] * 4, halfExtents=[he] * 4,
                                                collisionFramePositions=offsets, physicsClientId=c)
            lvis = -1 if self.kinematic else pb.createVisualShapeArray(
                [pb.GEOM_BOX] * 4, halfExtents=[he] * 4, visualFramePositions=offsets,
                rgbaColors=[[0.4, 0.3, 0.22, 1.0]] * 4, physicsClientId=c)
            legs = pb.createMultiBody(0.0, cols, lvis, top.tolist(), quat, physicsClientId=c)
            pb.changeDynamics(legs, -1, lateralFriction=s.friction, physicsClientId=c)
            bodies.append(legs)
        return bodies

    def _add_object(self, task: Any, object_file: Path | None) -> tuple[int, np.ndarray]:
        """The task's object at its start pose; returns the body and its centre of mass in
        the body frame (pybullet poses bodies by their centre of mass)."""
        c = self.cid
        spec, shape = task.object, task.object.shape
        color = list(spec.color)
        visual = not self.kinematic
        com = object_com(spec)
        vis = -1
        if isinstance(shape, Cuboid):
            he = [v / 2 for v in shape.size]
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=he, physicsClientId=c)
            if visual:
                vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=he, rgbaColor=color, physicsClientId=c)
        elif isinstance(shape, Cylinder):
            col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=shape.radius, height=shape.height, physicsClientId=c)
            if visual:
                vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=shape.radius, length=shape.height,
                                           rgbaColor=color, physicsClientId=c)
        elif isinstance(shape, (Bottle, MeshShape)):
            mesh = spec.mesh
            if object_file is not None:  # convex decomposition: an .obj of convex parts
                col = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(object_file), physicsClientId=c)
            else:  # pybullet takes the convex hull of the vertices
                col = pb.createCollisionShape(pb.GEOM_MESH, vertices=np.asarray(mesh.convex_hull.vertices).tolist(),
                                              physicsClientId=c)
            if visual:
                vis = pb.createVisualShape(pb.GEOM_MESH, vertices=np.asarray(mesh.vertices).tolist(),
                                           indices=np.asarray(mesh.faces).ravel().tolist(), rgbaColor=color,
                                           physicsClientId=c)
        else:
            raise RpoError(f"object.shape: the pybullet backend cannot build {type(shape).__name__}")
        pos, orn = _pose_to_pb(task.start_pose())  # createMultiBody takes the body frame's pose
        body = pb.createMultiBody(spec.mass, col, vis, pos, orn, baseInertialFramePosition=com.tolist(),
                                  physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=spec.friction, physicsClientId=c)
        return body, com

    # ------------------------------------------------------------------ state

    def object_state(self) -> tuple:
        """The object's raw pybullet base pose (centre-of-mass frame): (pos, quat)."""
        return pb.getBasePositionAndOrientation(self.object, physicsClientId=self.cid)

    def object_pose(self) -> np.ndarray:
        """World pose of the object's body frame (its mesh frame, not its centre of mass)."""
        pos, orn = self.object_state()
        return _pb_to_pose(pos, orn) @ make_transform(None, -self.object_com)

    def set_object_pose(self, T: np.ndarray) -> None:
        pos, orn = _pose_to_pb(np.asarray(T, float) @ make_transform(None, self.object_com))
        pb.resetBasePositionAndOrientation(self.object, pos, orn, physicsClientId=self.cid)
        pb.resetBaseVelocity(self.object, [0, 0, 0], [0, 0, 0], physicsClientId=self.cid)

    def set_joints(self, joints: Sequence[int], values: Sequence[float]) -> None:
        values = [[float(v)] for v in values]
        pb.resetJointStatesMultiDof(self.robot, list(joints), values, [[0.0]] * len(values),
                                    physicsClientId=self.cid)

    def get_joints(self, joints: Sequence[int]) -> np.ndarray:
        states = pb.getJointStates(self.robot, joints, physicsClientId=self.cid)
        return np.array([s[0] for s in states], float)

    def link_pose(self, link: int) -> np.ndarray:
        st = pb.getLinkState(self.robot, link, computeForwardKinematics=True, physicsClientId=self.cid)
        return _pb_to_pose(st[4], st[5])

    def close(self) -> None:
        _close_world(self.cid, self.serial)


def _close_world(cid: int, serial: int) -> None:
    """Disconnect client ``cid`` if it still belongs to the world ``serial``."""
    if _LIVE_WORLDS.get(cid) != serial:
        return
    del _LIVE_WORLDS[cid]
    try:
        pb.disconnect(physicsClientId=cid)
    except Exception:  # already gone (e.g. the GUI window was closed)
        pass

