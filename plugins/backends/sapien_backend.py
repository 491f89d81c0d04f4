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

The scenes are built in :mod:`~rpo_plugins.backends._sapien_scene`; the loops of
``execute``, ``step``, settling and snapshots are the template
:class:`~rpo_plugins.backends._base.SceneBackend`, to which this module gives SAPIEN's
physics hooks.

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

import math
import tempfile
import warnings
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from rpo_framework import hookimpl
from rpo_framework.errors import BackendUnavailable, RpoError
from rpo_framework.geometry import make_transform
from rpo_framework.interfaces import Observation
from rpo_framework.perception import CameraFrame, default_cameras, make_observation, report_camera
from rpo_framework.robot import robot_config
from rpo_framework.scene import MeshShape

from ._base import SceneBackend, SceneRobot
from ._common import ARM_NAMES, COLLISION_TOLERANCE
from ._gui import HINT as GUI_HINT, RealTimePacer, display_problem
from ._sapien_scene import (  # noqa: F401  (the physics tuning re-exported for callers of this module)
    ARM_DAMPING,
    ARM_STIFFNESS,
    COMPLIANCE_SATURATION,
    CONTACT_COUNT_DISTANCE,
    CONTACT_OFFSET,
    FLOOR_FRICTION,
    INSTALL_HINT,
    QUERY_CONTACT_OFFSET,
    RESTITUTION,
    ROBOT_FRICTION,
    SOLVER_ITERATIONS,
    _COLORS,
    _LIGHT,
    _OBJECT_LABEL,
    _SKY,
    _Scene,
    _decompose,
    _matrix,
    _pair_friction,
    _pose,
    _sapien,
    render_available,
)


@hookimpl
def rpo_register_backends():
    return [SapienBackend]


# --------------------------------------------------------------------------------- robot


class SapienRobot(SceneRobot):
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

    def _penetrations(self) -> Iterator[tuple[str | None, str | None]]:
        w = self._w
        w.scene.step()  # contact generation at the poses just set (nothing is integrated after)
        name_of = w.name_of
        for c in w.contacts():
            if min(p.separation for p in c.points) < -COLLISION_TOLERANCE:
                b0, b1 = c.bodies
                yield name_of.get(b0.entity.per_scene_id), name_of.get(b1.entity.per_scene_id)


# ------------------------------------------------------------------------------- backend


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
        super().__init__(time_step=time_step, gui=gui)
        self._viewer: Any = None
        self._drawn: tuple[list[Any], list[Any]] = ([], [])
        self.use_renderer = cameras == "render" or (cameras == "auto" and render_available())
        self._rays: dict[Any, tuple] = {}
        self._cameras: dict[Any, Any] = {}

    @property
    def task(self) -> Any:
        return self._task

    # ------------------------------------------------------------------ scene

    def _build_worlds(self, task: Any) -> None:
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

    def _physics_step(self) -> None:
        self._phys.scene.step()

    def _object_velocity(self) -> tuple[Any, Any]:
        obj = self._phys.object
        return obj.get_linear_velocity(), obj.get_angular_velocity()

    # ------------------------------------------------------------------ state

    def robot_configuration(self) -> np.ndarray:
        w = self._require()
        return w.qpos()[w.arm_dof]

    def _teleport_arms(self, q: np.ndarray) -> None:
        w = self._phys
        full = np.zeros(w.dof)
        full[w.arm_dof] = q
        w.set_qpos(full)

    def _save_state(self) -> bytes:
        """The full PhysX state (``PhysxCpuSystem.pack``: bodies and articulation)."""
        return self._phys.system.pack()

    def _load_state(self, state: bytes) -> None:
        self._phys.system.unpack(state)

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

    def _contact_points(self, a: str, b: str) -> Iterator[Any]:
        """SAPIEN's contact points (separation within ``CONTACT_COUNT_DISTANCE``) between
        entities ``a`` and ``b`` after the last physics step."""
        name_of = self._phys.name_of
        for c in self._phys.contacts():
            b0, b1 = c.bodies
            na, nb = name_of.get(b0.entity.per_scene_id), name_of.get(b1.entity.per_scene_id)
            if {na, nb} == {a, b} or (a == b and na == nb == a):
                yield from (p for p in c.points if p.separation <= CONTACT_COUNT_DISTANCE)

    def _count_contacts(self, a: str, b: str) -> int:
        return sum(1 for _ in self._contact_points(a, b))

    def _contact_force(self, a: str, b: str) -> float:
        # a point's impulse over the step is its force times the step; its normal part is the
        # normal force (pybullet's contact normal force; friction is not counted)
        return float(sum(abs(np.dot(p.impulse, p.normal)) for p in self._contact_points(a, b)) / self.time_step)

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
