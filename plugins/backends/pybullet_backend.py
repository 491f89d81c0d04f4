"""The pybullet simulator backend: physics, simulated RGB-D cameras, kinematics, collisions.

Two pybullet clients per backend, both ``DIRECT`` (the physics one ``GUI`` on request) and
neither the global default client, so several backends can live in one process:

* the **physics world** holds the robot (palm compliance joints active), the surfaces and
  the dynamic object; only :meth:`PybulletBackend.execute`, :meth:`~PybulletBackend.step`
  and the explicit setters change it;
* the **query world** is a kinematics-only twin (palm joints fixed at 0, nothing ever
  stepped) in which :class:`PybulletRobot` answers FK, IK and collision queries by
  teleporting its own copy of the robot. It mirrors the physics world's object pose before
  every query, so queries see the true scene yet can never disturb it.

Collision names (``Robot.in_collision`` allow-lists, :meth:`PybulletBackend.contacts`):
``arm_left``/``arm_right`` (links 1-7), ``palm_left``/``palm_right`` (palm body and gel
pad), ``robot_body``, ``object``, and each surface's name (the robot's own table link is
the surface of ``kind: table``, ``"table"`` when the task lists none); the physics world
also has an invisible ``floor`` at z = 0 under the table.

Beyond the :class:`~rpo_framework.interfaces.Robot` interface, :class:`PybulletRobot`
offers ``ik(..., restarts=, avoid_collisions=, q_other=, allow=, check_object=)``,
``plan_transit(..., allow=, seed=, simplify=)``, ``jacobian(arm, q_arm)``,
``compliance_travel(arm)``, ``link_pose(link, q)`` and the context manager
``object_at(T)`` (collision queries against a hypothetical object pose). What does not
depend on pybullet (the numpy IK, IK restarts, path checks, OMPL transit planning, the time
parametrisation of ``execute``) is shared with the SAPIEN backend in
:mod:`rpo_plugins.backends._common`.
"""

from __future__ import annotations

import itertools
import tempfile
import warnings
import weakref
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from rpo_framework import hookimpl
from rpo_framework.errors import BackendUnavailable, RpoError
from rpo_framework.geometry import invert, make_transform, matrix_to_quat, pose_error
from rpo_framework.interfaces import ExecutionResult, JointTrajectory, Observation
from rpo_framework.perception import CameraFrame, default_cameras, make_observation, report_camera, robot_config
from rpo_framework.scene import Bottle, Cuboid, Cylinder, MeshShape

from ._common import (  # noqa: F401  (constants re-exported for callers of this module)
    SceneBackend,
    APPROACH_SPEED,
    ARM_NAMES,
    COLLISION_TOLERANCE,
    IK_TOL_DEG,
    IK_TOL_M,
    SETTLE_ANG,
    SETTLE_LIMIT_S,
    SETTLE_LIN,
    SETTLE_MAX_S,
    SETTLE_MIN_S,
    SETTLE_TOL,
    TRACK_TOL,
    ArmChain,
    ChainRobot,
    absolute_mesh_paths,
    arm_chain,
    box_surface_geometry,
    check_trajectory,
    execution_targets,
    kinematic_urdf,
    object_com,
    robot_pair,
    urdf_text,
)
from ._gui import HINT as GUI_HINT, RealTimePacer, x11_problem

def _import_pybullet():
    """Import pybullet without its build banner (printed from C onto stderr at import)."""
    import os
    import sys

    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            import pybullet
    except ImportError:  # pragma: no cover - pybullet is a hard dependency of rpo
        return None
    finally:
        _flush_c_stdio()
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


def _flush_c_stdio() -> None:
    """Flush the C library's stdio buffers, so that what they hold goes where the file
    descriptors point now."""
    import ctypes

    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - no C library to flush
        pass


pb = _import_pybullet()

#: Pixel sampling position of pybullet's TinyRenderer (see rpo_framework.perception).
TINY_PIXEL_OFFSET = (0.0, 1.0)
#: Length (m) of the axes that ``draw`` shows for a pose (a palm contact) in the GUI.
DEBUG_AXIS_M = 0.05



@hookimpl
def rpo_register_backends():
    return [PybulletBackend]


# ------------------------------------------------------------------------------- helpers


_urdf_text, _kinematic_urdf = urdf_text, kinematic_urdf
_ArmChain, _arm_chain = ArmChain, arm_chain  # the IK now lives in _common (shared with sapien)


def _pose_to_pb(T: np.ndarray) -> tuple[list[float], list[float]]:
    T = np.asarray(T, float)
    return T[:3, 3].tolist(), matrix_to_quat(T[:3, :3]).tolist()


def _pb_to_pose(pos, orn) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.reshape(pb.getMatrixFromQuaternion(orn), (3, 3))
    T[:3, 3] = pos
    return T


@contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence C-level output on stdout (pybullet's VHACD prints its whole log there)."""
    import os
    import sys

    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # captured or replaced stdout: nothing to do
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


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
        text = _urdf_text()
        urdf = tmpdir / ("yumi_palms_kinematic.urdf" if kinematic else "yumi_palms.urdf")
        urdf.write_text(absolute_mesh_paths(_kinematic_urdf(text) if kinematic else text))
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


# --------------------------------------------------------------------------------- robot


class PybulletRobot(ChainRobot):
    """Kinematics and collision queries, answered in the backend's query world.

    Configurations are ``(14,)``: left arm then right arm, each in ``arm_joint_order``.
    Every query leaves the physics world untouched. IK, Jacobians, path checks and transit
    planning are :class:`~rpo_plugins.backends._common.ChainRobot`'s; this class gives
    them pybullet's FK and contacts.
    """

    def __init__(self, backend: "PybulletBackend"):
        w = backend._kin
        super().__init__(backend, [w.limits[j][0] for j in w.all_arm_joints],
                         [w.limits[j][1] for j in w.all_arm_joints])
        self._w: _World = w
        self._object_synced: tuple | None = None
        self._current_arm: dict[str, np.ndarray | None] = {arm: None for arm in ARM_NAMES}

    # ------------------------------------------------------------------ basics

    def _set_arm(self, arm: str, q7: np.ndarray) -> None:
        q7 = np.asarray(q7, float)
        cur = self._current_arm[arm]
        if cur is not None and np.array_equal(cur, q7):
            return
        self._w.set_joints(self._w.arm_joints[arm], q7.tolist())
        self._current_arm[arm] = q7.copy()

    def _set_q(self, q: np.ndarray) -> None:
        q = self._check_q(q)
        self._set_arm("left", q[:7])
        self._set_arm("right", q[7:])

    def fk(self, arm: str, q_arm: np.ndarray) -> np.ndarray:
        """World pose (4x4) of ``yumi_tip_<arm>`` at the arm's joint values (palm joint at 0)."""
        self._check_arm(arm)
        self._set_arm(arm, np.asarray(q_arm, float).reshape(7))
        return self._w.link_pose(self._w.tip_link[arm])

    def compliance_travel(self, arm: str) -> float:
        """How far (m) the palm gives way along its normal before it is rigid: the summed
        travel of its palm and gel compliance joints."""
        self._check_arm(arm)
        w = self._backend._phys
        return float(sum(w.limits[j][1] - w.limits[j][0] for j in w.compliance_joints[arm]))

    def link_pose(self, link: str, q: np.ndarray) -> np.ndarray:
        """World pose of any URDF link (e.g. ``yumi_link_7_r``) at the configuration ``q`` (14,)."""
        self._set_q(q)
        return self._w.link_pose(self._w.link_index[link])

    # ------------------------------------------------------------------ collisions

    def _sync_object(self) -> None:
        if self._object_override is not None:
            key = ("override", self._object_override.tobytes())
        else:
            key = self._backend._phys.object_state()
        if key != self._object_synced:
            T = self._object_override if self._object_override is not None else self._backend._phys.object_pose()
            self._w.set_object_pose(T)
            self._object_synced = key

    def _contacts(self, allowed: frozenset, check_object: bool, first_only: bool) -> list[tuple[str, str]]:
        w = self._w
        pb.performCollisionDetection(physicsClientId=w.cid)
        found: list[tuple[str, str]] = []
        name_of = w.name_of
        for cp in pb.getContactPoints(bodyA=w.robot, physicsClientId=w.cid):
            if cp[8] >= -COLLISION_TOLERANCE:
                continue
            pair = robot_pair(name_of.get((cp[1], cp[3])), name_of.get((cp[2], cp[4])), allowed, check_object)
            if pair is None:
                continue
            found.append(pair)
            if first_only:
                break
        return found


# ------------------------------------------------------------------------------- backend


@dataclass
class _Snapshot:
    """A saved physics state (pybullet state id) and the joint targets held at the time."""

    state_id: int
    targets: np.ndarray
    owner: int  # id() of the backend that made it
    world: int  # serial of its physics world


class PybulletBackend(SceneBackend):
    """pybullet physics, cameras and robot queries for one task (see the module notes).

    Settings (``task.backend_settings``): ``gui`` (open the pybullet GUI for the physics
    world, ``rpo run --gui``: execution paced to real time, each step's planned clouds and
    palm contacts drawn; refused at once where no X display can be reached) and
    ``time_step`` (physics step in seconds, default 1/240).
    """

    name = "pybullet"

    def __init__(self, gui: bool = False, time_step: float = 1.0 / 240.0, **unknown: Any):
        if unknown:
            raise RpoError("backend_settings: unknown settings for the pybullet backend",
                           [f"backend_settings.{k}: unknown setting (known: gui, time_step)" for k in sorted(unknown)])
        if pb is None:
            raise BackendUnavailable("the pybullet backend needs the 'pybullet' package (pip install pybullet)")
        if not (isinstance(time_step, (int, float)) and 1e-4 <= float(time_step) <= 0.05):
            raise RpoError("backend_settings.time_step: expected a number of seconds in [0.0001, 0.05]")
        if gui:  # before anything is built: pybullet's GUI ends the whole process without an X server
            problem = x11_problem()
            if problem:
                raise BackendUnavailable(f"the pybullet GUI (--gui, backend_settings.gui) cannot open: {problem}; "
                                         f"{GUI_HINT}")
        self.gui = bool(gui)
        self.time_step = float(time_step)
        self._task = None
        self._phys: _World | None = None
        self._kin: _World | None = None
        self._robot: PybulletRobot | None = None
        self._start: _Snapshot | None = None
        self._targets = np.zeros(14)
        self._obs_rng = np.random.default_rng(0)
        self._plan_rng = np.random.default_rng(0)
        cfg = robot_config()
        self._arm_force = float(cfg["arm_control"]["max_force"])
        self._arm_kp = float(cfg["arm_control"]["position_gain"])
        self._arm_kd = float(cfg["arm_control"]["velocity_gain"])
        comp = cfg["compliance"]
        self._comp_gains = [float(g) for g in comp["position_gains"]]
        self._comp_force = float(comp["max_force_N"])
        self._finalizer = weakref.finalize(self, PybulletBackend._release, [])

    # ------------------------------------------------------------------ scene

    def build_scene(self, task: Any) -> None:
        """Create the robot (home), the task's surfaces and object, let the object settle,
        and remember that state as the scene's start (:meth:`reset`)."""
        self._close_worlds()
        self._task = task
        # The robot descriptions and the object's decomposition are files only while
        # pybullet loads them.
        with tempfile.TemporaryDirectory(prefix="rpo_pybullet_") as tmpdir:
            tmp = Path(tmpdir)
            object_file = self._decompose(task, tmp)
            self._phys = _World(task, kinematic=False, gui=self.gui, time_step=self.time_step, tmpdir=tmp,
                                object_file=object_file)
            self._kin = _World(task, kinematic=True, gui=False, time_step=self.time_step, tmpdir=tmp,
                               object_file=object_file)
        self._finalizer.detach()
        self._finalizer = weakref.finalize(self, PybulletBackend._release,
                                           [(w.cid, w.serial) for w in (self._phys, self._kin)])
        self._robot = PybulletRobot(self)
        self._init_motors()
        self.set_robot_configuration(self._robot.home())
        self._settle()
        self._start = self.snapshot()
        self.reset(task.planner.seed)

    @staticmethod
    def _decompose(task: Any, tmp: Path) -> Path | None:
        """Convex decomposition of a ``collision: decomposed`` mesh (VHACD), as an .obj of parts."""
        shape = task.object.shape
        if not (isinstance(shape, MeshShape) and shape.collision == "decomposed"):
            return None
        src, out = tmp / "object.obj", tmp / "object_vhacd.obj"
        task.object.mesh.export(str(src))
        try:
            with _quiet_stdout():
                pb.vhacd(str(src), str(out), str(tmp / "vhacd.log"), resolution=100000, maxNumVerticesPerCH=64)
        except Exception as exc:  # pybullet raises its own error type for VHACD failures
            warnings.warn(f"convex decomposition of {shape.file} failed ({exc}); using its convex hull")
            return None
        if not out.is_file() or out.stat().st_size == 0:
            warnings.warn(f"convex decomposition of {shape.file} produced nothing; using its convex hull")
            return None
        return out

    def _init_motors(self) -> None:
        w = self._phys
        c, r = w.cid, w.robot
        # Default velocity motors off everywhere, then the compliance springs.
        for j in w.movable:
            pb.setJointMotorControl2(r, j, pb.VELOCITY_CONTROL, targetVelocity=0, force=0, physicsClientId=c)
        for arm in ARM_NAMES:
            for j, gain in zip(w.compliance_joints[arm], self._comp_gains):
                pb.setJointMotorControl2(r, j, pb.POSITION_CONTROL, targetPosition=0.0, targetVelocity=0.0,
                                         positionGain=gain, velocityGain=1.0, force=self._comp_force,
                                         physicsClientId=c)

    def _command(self, q: Sequence[float], qd: Sequence[float] | None = None) -> None:
        w = self._phys
        n = len(w.all_arm_joints)
        pb.setJointMotorControlArray(
            w.robot, w.all_arm_joints, pb.POSITION_CONTROL, targetPositions=list(q),
            targetVelocities=list(qd) if qd is not None else [0.0] * n, forces=[self._arm_force] * n,
            positionGains=[self._arm_kp] * n, velocityGains=[self._arm_kd] * n, physicsClientId=w.cid)

    def _settle(self) -> None:
        w = self._phys
        steps_min = int(round(SETTLE_MIN_S / self.time_step))
        steps_max = int(round(SETTLE_LIMIT_S / self.time_step))
        for k in range(steps_max):
            pb.stepSimulation(physicsClientId=w.cid)
            if k >= steps_min:
                lin, ang = pb.getBaseVelocity(w.object, physicsClientId=w.cid)
                if np.linalg.norm(lin) < SETTLE_LIN and np.linalg.norm(ang) < SETTLE_ANG:
                    break

    # ------------------------------------------------------------------ state

    def robot_configuration(self) -> np.ndarray:
        w = self._require()
        return w.get_joints(w.all_arm_joints)

    def set_robot_configuration(self, q: np.ndarray) -> None:
        """Teleport the arms to ``q`` (14,) at rest, palms relaxed, and hold ``q``."""
        w = self._require()
        q = np.asarray(q, float).reshape(14)
        w.set_joints(w.all_arm_joints, q.tolist())
        for arm in ARM_NAMES:
            w.set_joints(w.compliance_joints[arm], [0.0] * len(w.compliance_joints[arm]))
        self._targets = q.copy()
        self._command(q)

    def snapshot(self) -> _Snapshot:
        """The full physics state (pybullet saveState) plus the joint targets being held."""
        w = self._require()
        sid = pb.saveState(physicsClientId=w.cid)
        snap = _Snapshot(sid, self._targets.copy(), id(self), w.serial)
        weakref.finalize(snap, PybulletBackend._remove_state, w.cid, w.serial, sid)
        return snap

    def restore(self, snapshot: _Snapshot) -> None:
        w = self._require()
        if not isinstance(snapshot, _Snapshot) or snapshot.owner != id(self) or snapshot.world != w.serial:
            raise ValueError("restore() needs a snapshot taken by this backend since its last build_scene()")
        pb.restoreState(snapshot.state_id, physicsClientId=w.cid)
        self._targets = snapshot.targets.copy()
        self._command(self._targets)

    @staticmethod
    def _remove_state(cid: int, serial: int, sid: int) -> None:
        if _LIVE_WORLDS.get(cid) == serial:
            try:
                pb.removeState(sid, physicsClientId=cid)
            except Exception:  # interpreter shutdown: pybullet may be half torn down
                pass

    # ------------------------------------------------------------------ physics

    def _pacer(self) -> Callable[[], None]:
        """What to call after each physics step of an execution: in the GUI, wait for the
        wall clock (real time), and stop the run with one message when the window was
        closed (pybullet then disconnects the client); otherwise nothing."""
        if not self.gui:
            return lambda: None
        tick, cid = RealTimePacer(self.time_step).tick, self._require().cid

        def connected() -> None:
            if not pb.isConnected(physicsClientId=cid):
                raise RpoError("the pybullet window was closed: the run stopped")

        def pace() -> None:
            tick()
            connected()

        connected()
        return pace

    def step(self, seconds: float) -> None:
        """Simulate ``seconds`` holding the current joint targets (in real time in the GUI)."""
        w = self._require()
        pace = self._pacer()
        listen = self.physics_listener
        for _ in range(int(round(max(0.0, seconds) / self.time_step))):
            pb.stepSimulation(physicsClientId=w.cid)
            pace()
            if listen is not None:
                listen(self.time_step)

    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        """Track ``trajectory`` under position control at the physics rate.

        Waypoints are interpolated linearly (targets and feed-forward velocities at every
        physics step); a trajectory that does not start at the current configuration is
        preceded by a straight approach at ``APPROACH_SPEED``. After the last waypoint the
        target is held until the joints are within ``SETTLE_TOL`` (at most
        ``SETTLE_MAX_S``). The object moves only through contact. ``ok`` is false when the
        arms end more than ``TRACK_TOL`` rad off the final waypoint. In the GUI the steps
        are paced to real time.
        """
        w = self._require()
        pace = self._pacer()
        q, dt = check_trajectory(trajectory)
        before = self.object_pose()
        targets, vel, q = execution_targets(q, dt, self.robot_configuration(), self.time_step)
        n = len(targets)
        c = w.cid
        listen, h = self.physics_listener, self.time_step
        for k in range(n):
            self._command(targets[k], vel[k])
            pb.stepSimulation(physicsClientId=c)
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
            pb.stepSimulation(physicsClientId=c)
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
        """Contact points (touching or penetrating) between entities ``a`` and ``b`` after
        the last physics step; names as in :meth:`PybulletRobot.in_collision`."""
        w = self._require()
        for n in (a, b):
            if n not in w.entities:
                raise RpoError(f"unknown body name {n!r}; names: {', '.join(sorted(w.entities))}")
        bodies_a = {body for body, _ in w.entities[a].parts}
        bodies_b = {body for body, _ in w.entities[b].parts}
        count = 0
        for ba in bodies_a:
            for bb in bodies_b:
                for cp in pb.getContactPoints(bodyA=ba, bodyB=bb, physicsClientId=w.cid):
                    if cp[8] > 1e-3:
                        continue
                    na, nb = w.name_of.get((cp[1], cp[3])), w.name_of.get((cp[2], cp[4]))
                    if {na, nb} == {a, b} or (a == b and na == nb == a):
                        count += 1
        return count

    # ------------------------------------------------------------------ cameras

    def _render(self, cam, seg: bool = True):
        w = self._require()
        flags = pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX if seg else pb.ER_NO_SEGMENTATION_MASK
        _, _, rgb, depth, labels = pb.getCameraImage(
            cam.width, cam.height, cam.gl_view, cam.gl_projection, renderer=pb.ER_TINY_RENDERER, flags=flags,
            lightDirection=[0.4, 0.2, 1.0], shadow=0, physicsClientId=w.cid)
        return rgb, depth, labels

    def observe(self) -> Observation:
        """Render the four cameras (task perception size and fov) and fuse the segmented
        object and surface clouds (see :func:`rpo_framework.perception.make_observation`)."""
        w = self._require()
        per = self._task.perception
        frames = []
        for cam in default_cameras(per.width, per.height, per.fov_deg):
            _, depth, labels = self._render(cam)
            depth = np.asarray(depth, np.float64).reshape(cam.height, cam.width)
            labels = np.asarray(labels, np.int64).reshape(cam.height, cam.width)
            frames.append(CameraFrame(cam, cam.depth_from_buffer(depth), labels, TINY_PIXEL_OFFSET))
        surface_labels: dict[str, list[int]] = {}
        for s in self._task.surfaces:
            if s.kind == "table":
                surface_labels[s.name] = [w.robot + ((w.table_link + 1) << 24)]
            else:
                surface_labels[s.name] = [w.surface_bodies[s.name][0]]
        return make_observation(frames, [w.object], surface_labels, per.n_points, self._obs_rng, per.noise)

    def render(self, width: int = 640, height: int = 480) -> np.ndarray | None:
        """RGB picture (H, W, 3) uint8 from the overview camera."""
        cam = report_camera().resized(width, height)
        rgb, _, _ = self._render(cam, seg=False)
        return np.asarray(rgb, np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    def draw(self, points: Sequence[tuple[np.ndarray, Sequence[float]]] = (), frames: Sequence[np.ndarray] = ()) -> None:
        """Debug points and axes in the GUI window (pybullet user debug items, which a
        DIRECT client does not keep), replacing those drawn before (see ``Backend.draw``)."""
        c = self._require().cid
        pb.removeAllUserDebugItems(physicsClientId=c)
        for pts, rgb in points:
            pts = np.asarray(pts, float).reshape(-1, 3)
            if len(pts):
                pb.addUserDebugPoints(pts.tolist(), [[float(x) for x in rgb]] * len(pts), pointSize=4,
                                      physicsClientId=c)
        for T in frames:
            T = np.asarray(T, float)
            for axis, rgb in zip(T[:3, :3].T, ((1, 0, 0), (0, 1, 0), (0, 0, 1))):
                pb.addUserDebugLine(T[:3, 3].tolist(), (T[:3, 3] + DEBUG_AXIS_M * axis).tolist(), rgb, lineWidth=3,
                                    physicsClientId=c)

    # ------------------------------------------------------------------ teardown

    def _close_worlds(self) -> None:
        for world in (self._phys, self._kin):
            if world is not None:
                world.close()
        self._phys = self._kin = self._robot = self._start = None

    def close(self) -> None:
        """Disconnect both pybullet clients (the backend can build a scene again)."""
        self._close_worlds()
        self._finalizer.detach()

    @staticmethod
    def _release(worlds: list[tuple[int, int]]) -> None:
        for cid, serial in worlds:
            _close_world(cid, serial)
