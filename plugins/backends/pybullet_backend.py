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
``object_at(T)`` (collision queries against a hypothetical object pose). The IK with its
restarts is the arm chains' (:mod:`rpo_framework.kinematics`); what else does not depend on
pybullet (path checks, OMPL transit planning, the time parametrisation of ``execute``) is
shared with the SAPIEN backend in :mod:`rpo_plugins.backends._common`; the loops of
``execute``, ``step``, settling and snapshots are the template :class:`~rpo_plugins.backends._base.SceneBackend`, to which this
module gives pybullet's physics hooks. The worlds themselves are built in
:mod:`rpo_plugins.backends._pybullet_world`.
"""

from __future__ import annotations

import tempfile
import weakref
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from rpo_framework import hookimpl
from rpo_framework.errors import BackendUnavailable, RpoError
from rpo_framework.interfaces import Observation
from rpo_framework.perception import CameraFrame, default_cameras, make_observation, report_camera
from rpo_framework.robot import robot_config
from rpo_framework.scene import MeshShape

from ._base import SceneBackend, SceneRobot, Snapshot
from ._common import (  # noqa: F401  (constants re-exported for callers of this module)
    APPROACH_SPEED,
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
    box_surface_geometry,
    check_trajectory,
    execution_targets,
    object_com,
    robot_pair,
)
from ._gui import HINT as GUI_HINT, RealTimePacer, x11_problem
from ._pybullet_world import _LIVE_WORLDS, _World, _close_world, pb
from ._vhacd import decompose

#: Pixel sampling position of pybullet's TinyRenderer (see rpo_framework.perception).
TINY_PIXEL_OFFSET = (0.0, 1.0)
#: Length (m) of the axes that ``draw`` shows for a pose (a palm contact) in the GUI.
DEBUG_AXIS_M = 0.05


@hookimpl
def rpo_register_backends():
    return [PybulletBackend]


# ------------------------------------------------------------------------------- helpers




# --------------------------------------------------------------------------------- robot


class PybulletRobot(SceneRobot):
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

    def _penetrations(self) -> Iterator[tuple[str | None, str | None]]:
        w = self._w
        pb.performCollisionDetection(physicsClientId=w.cid)
        name_of = w.name_of
        for cp in pb.getContactPoints(bodyA=w.robot, physicsClientId=w.cid):
            if cp[8] < -COLLISION_TOLERANCE:
                yield name_of.get((cp[1], cp[3])), name_of.get((cp[2], cp[4]))


# ------------------------------------------------------------------------------- backend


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
        super().__init__(time_step=time_step, gui=gui)
        cfg = robot_config()
        self._arm_kp = float(cfg["arm_control"]["position_gain"])
        self._arm_kd = float(cfg["arm_control"]["velocity_gain"])
        self._comp_gains = [float(g) for g in cfg["compliance"]["position_gains"]]
        self._finalizer = weakref.finalize(self, PybulletBackend._release, [])

    # ------------------------------------------------------------------ scene

    def _build_worlds(self, task: Any) -> None:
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

    @staticmethod
    def _decompose(task: Any, tmp: Path) -> Path | None:
        """Convex decomposition of a ``collision: decomposed`` mesh (VHACD), as an .obj of parts."""
        shape = task.object.shape
        if not (isinstance(shape, MeshShape) and shape.collision == "decomposed"):
            return None
        src, out = tmp / "object.obj", tmp / "object_vhacd.obj"
        task.object.mesh.export(str(src))
        return decompose(src, out, tmp / "vhacd.log", str(shape.file))

    def _init_drives(self) -> None:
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

    def _physics_step(self) -> None:
        pb.stepSimulation(physicsClientId=self._phys.cid)

    def _object_velocity(self) -> tuple[Any, Any]:
        w = self._phys
        return pb.getBaseVelocity(w.object, physicsClientId=w.cid)

    # ------------------------------------------------------------------ state

    def robot_configuration(self) -> np.ndarray:
        w = self._require()
        return w.get_joints(w.all_arm_joints)

    def _teleport_arms(self, q: np.ndarray) -> None:
        w = self._phys
        w.set_joints(w.all_arm_joints, q.tolist())
        for arm in ARM_NAMES:
            w.set_joints(w.compliance_joints[arm], [0.0] * len(w.compliance_joints[arm]))

    def _save_state(self) -> int:
        return pb.saveState(physicsClientId=self._phys.cid)

    def _load_state(self, state: int) -> None:
        pb.restoreState(state, physicsClientId=self._phys.cid)

    def snapshot(self) -> Snapshot:
        """The full physics state (pybullet saveState) plus the joint targets being held;
        the saved state is removed from pybullet when the snapshot is dropped."""
        snap = super().snapshot()
        w = self._phys
        weakref.finalize(snap, PybulletBackend._remove_state, w.cid, w.serial, snap.state)
        return snap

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

    def _contact_points(self, a: str, b: str) -> Iterator[tuple]:
        """pybullet's contact points (within 1 mm) between entities ``a`` and ``b``."""
        w = self._phys
        bodies_a = {body for body, _ in w.entities[a].parts}
        bodies_b = {body for body, _ in w.entities[b].parts}
        for ba in bodies_a:
            for bb in bodies_b:
                for cp in pb.getContactPoints(bodyA=ba, bodyB=bb, physicsClientId=w.cid):
                    if cp[8] > 1e-3:
                        continue
                    na, nb = w.name_of.get((cp[1], cp[3])), w.name_of.get((cp[2], cp[4]))
                    if {na, nb} == {a, b} or (a == b and na == nb == a):
                        yield cp

    def _count_contacts(self, a: str, b: str) -> int:
        return sum(1 for _ in self._contact_points(a, b))

    def _contact_force(self, a: str, b: str) -> float:
        return float(sum(cp[9] for cp in self._contact_points(a, b)))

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
