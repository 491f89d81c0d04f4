"""Shared machinery of the palm skills (public: third-party skills build on it too).

The six skills of Hogan et al. (2020) used by the paper keep *sticking contact*: once the
palms touch the object, the object moves rigidly with them, so a subgoal ``T_o`` (a world
frame transform of the object) is realised by moving every palm in contact by the same
``T_o``. :class:`PalmSkill` turns ``(T_pc, T_o)`` into a motion in phases:

1. **transit** (execution only): from wherever the robot is to the pre-contact
   configuration, arms the skill does not use going home, by the skill's
   :class:`~rpo_framework.motion.Transit` (``transit_*`` settings): straight joint lines,
   OMPL plans from ``robot.plan_transit`` or via configurations, every path re-checked at
   0.01 rad before it runs.
2. **approach**: each palm moves along its normal from ``approach_distance`` behind the
   contact pose (``T_pc`` shifted along its ``+y``) onto ``T_pc``.
3. **press**: the palm moves on along ``-y`` into the object, slowly (:meth:`PalmSkill.press`):
   through the travel of the passive wrist compliance (the prismatic palm and gel joints,
   7.75 mm right, 10 mm left) and ``press_depth`` beyond it. The compliance alone only gives
   about 1 N, spread unevenly over the pad (one contact point carries it), which does not
   hold the object in rotation; the last fraction of a millimetre loads the contact through
   the arm. Pushing only touches the face (``press_through_compliance`` off): pressing a
   free object just moves it.
4. **manipulate**: under sticking contact every palm follows ``T(s) @ T_press``, where
   ``T(s)`` interpolates the object transform from the identity to ``T_o`` *about the
   object's centroid* (translation of the centroid linear, rotation slerped). Subclasses
   give the keyframes (:meth:`PalmSkill.object_keyframes`): a planar path for pull/push,
   lift-carry-place for the grasps.
5. **release**: the palms back off along their normals by the press plus
   ``retreat_distance``.
6. **retract** (execution only): back to the home configuration (a transit again).

Contact refinement (paper appendix): before anything else each ``T_pc`` is moved along its
normal onto the cloud, orientation unchanged (:func:`refine_contact`): to the first
surface the palm meets along that line (the least deep dense-cloud point within
``refine_first_hit`` of it), at the median depth of the cloud points within
``refine_surface_radius`` of the line, so that depth noise does not put the contact off the
face. With ``refine_on_faces`` (off by default) a cloud with planar faces is refined onto
the face the palm faces instead (:func:`refine_onto_face`).

``feasible`` runs the two-stage FeasibleMotion of :mod:`rpo_framework.feasibility` on the
sparse Cartesian motion (a :class:`~rpo_framework.motion.CartesianMotion`, waypoints
``check_step`` / ``check_angle_deg`` apart);
``execute`` densifies the checked motion (IK every ``exec_step`` / ``exec_angle_deg``,
seeded from the checked joint path), time-parametrises it with the phase speeds and runs
it with ``backend.execute``. The object is moved only by frictional contact with the
palms: nothing attaches or teleports it, so when the palms slip, the object slips.
Execution then measures the achieved transform ``T_achieved = T_after @ inv(T_before)``,
its error to the request (distance of the object frame and geodesic angle between the
reached pose and ``T_o @ T_before``) and whether every palm kept touching the object
during the manipulation (``backend.contacts``, every ``monitor_dt``). With
``guarded_press`` (off by default) the approach and press find each face by touch and the
later phases follow with the offsets found (:class:`rpo_framework.grip.GuardedPress`).

Contact poses ``T_pc`` are world poses of the tip frames ``yumi_tip_*``: ``T_pc[:3, 1]`` is
the outward normal of the touched face (the pad presses along ``-y``) and ``T_pc[:3, 2]``
the palm's front (pointing away from the wrist). ``params.T_pc`` holds one entry per arm
in :attr:`PalmSkill.arms`.
"""

from __future__ import annotations

import abc
import time
from typing import Any, ClassVar

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree

from .cloud_cache import RootCache
from .feasibility import EXEC_JUMP, check_motion
from .geometry import (Plane, cloud_faces, geodesic_angle, invert, make_transform, pose_error, slerp_rotations,
                       transform_points)
from .grip import GuardedPress
from .interfaces import (Backend, CloudState, ExecutionResult, FailureMode, Feasibility, JointTrajectory, Robot,
                         Skill, SkillParams)
from .motion import CartesianMotion, FeasibilitySettings, MotionSegment, Transit, TransitSettings
from .motion.keyframes import (interpolate_poses, object_frame_path, planar_about, shift_carried,  # noqa: F401
                               steps_between)  # (re-exported: plugins and the skill template import them from here)
from .robot import along_normal, palm_name
from .settings import PluginSettings, settings_from_defaults
from .trial import SUCCESS_CM, SUCCESS_DEG

__all__ = [
    "COMMON_SETTINGS",
    "CartesianMotion",
    "LiftPalmSkill",
    "LiftSkillSettings",
    "MotionSegment",
    "PalmSkill",
    "PalmSkillSettings",
    "PlanarPalmSkill",
    "interpolate_poses",
    "object_frame_path",
    "palm_name",
    "planar_about",
    "refine_contact",
    "refine_onto_face",
    "steps_between",
]


class PalmSkillSettings(PluginSettings):
    """Settings every palm skill accepts (``task.skill_settings[name]`` overrides them); a
    skill family or skill subclasses this model to add settings or give new defaults."""

    # ---- contact: approach, press, release
    press_depth: float = Field(0.001, description="m pressed into the object (beyond the compliance travel, see below)")
    press_through_compliance: bool = Field(True, description="press past the wrist compliance's travel first")
    compliance_travel: float = Field(-1.0, description="m of palm compliance per arm; negative: read from the robot")
    approach_distance: float = Field(0.05, description="m behind the contact pose where the approach starts")
    retreat_distance: float = Field(0.05, description="m the palms back off after the manipulation")

    # ---- speeds
    speed: float = Field(0.05, description="m/s of the palms while manipulating")
    angular_speed: float = Field(0.5, description="rad/s of the palms while manipulating")
    approach_speed: float = Field(0.08, description="m/s approach and release")
    press_speed: float = Field(0.01, description="m/s pressing into the object")

    # ---- transit moves (execution only)
    transit_speed: float = Field(1.0, description="rad/s of the fastest joint on transit moves")
    transit_timeout: float = Field(2.0, description="s for an OMPL transit plan")
    transit_attempts: int = Field(3, description="OMPL plans tried before a transit fails")
    transit_check_step: float = Field(0.01, description="rad between collision checks of a transit path")
    transit_via_back: float = Field(0.06, description="m, via configuration for hard transits: palm backed off ...")
    transit_via_up: float = Field(0.06, description="m ... and raised")

    # ---- execution
    return_home: bool = Field(True, description="retract to the home configuration after the release")
    settle_s: float = Field(0.5, description="s of simulation after the release before measuring")
    dt: float = Field(0.02, description="s between waypoints of the executed joint trajectories")

    # ---- waypoints: FeasibleMotion's sparse checks, execution's dense IK
    check_step: float = Field(0.02, description="m between waypoints in FeasibleMotion")
    check_angle_deg: float = Field(10.0, description="deg between waypoints in FeasibleMotion")
    approach_check_step: float = Field(0.08, description="m between approach / release waypoints in FeasibleMotion")
    exec_step: float = Field(0.005, description="m between IK waypoints on execution")
    exec_angle_deg: float = Field(2.0, description="deg between IK waypoints on execution")

    # ---- FeasibleMotion thresholds (the skill's FeasibilitySettings)
    max_joint_jump: float = Field(0.6, description="rad, FeasibleMotion")
    min_manipulability: float = Field(2e-4, description="Yoshikawa measure, FeasibleMotion")
    start_attempts: int = Field(8, description=(
        "FeasibleMotion: start configurations the whole path is tried from (with 2, 7.5 % of the oracle's "
        "grasp-reorients passed on 8 benchmark poses; with 8, 22.5 %, at 1.7x the check time)"))

    # ---- contact refinement
    refine_contacts: bool = Field(True, description="contact refinement along the palm normal on the dense cloud")
    refine_max_dist: float = Field(0.03, description="m searched either side of T_pc along the normal")
    refine_max_offset: float = Field(0.01, description="m: no cloud point this close to the searched line, "
                                                       "no refinement")
    refine_first_hit: float = Field(0.004, ge=0.0, description=(
        "m: the refined contact is the first surface along the normal among the cloud points this close to "
        "the line (refine_contact); 0: the point nearest the line"))
    refine_surface_radius: float = Field(0.01, description="m: the depth is the median of the cloud points this "
                                                           "near the normal line (0: the found point's own)")
    refine_on_faces: bool = Field(False, description=(
        "refine onto the planar face the palm faces where the cloud has planar faces (refine_onto_face) instead "
        "of onto the nearest point; off: the bookshelf sweep gave 5/10 with it, 8/10 without (docs/clouds.md)"))
    refine_face_deg: float = Field(25.0, gt=0.0, lt=90.0, description="deg: a face qualifies when its normal is "
                                                                      "this close to the palm's")

    # ---- measuring the execution
    monitor_dt: float = Field(0.25, description="s between contact checks while manipulating")
    guarded_press: bool = Field(False, description=(
        "find each face by touch before pressing (rpo_framework.grip): the approach stops guard_margin short, "
        "the palm advances until its force reaches touch_force, then presses the planned depth from there"))
    touch_force: float = Field(0.3, gt=0.0, description="N: a palm's normal force that counts as touching the face")
    guard_margin: float = Field(0.003, gt=0.0, description="m searched either side of the proposed contact")
    guard_step: float = Field(0.0002, gt=0.0, description="m a searching palm advances per dt")
    success_cm: float = Field(SUCCESS_CM, description="cm: an execution succeeds within this distance ...")
    success_deg: float = Field(SUCCESS_DEG, description="... and this angle (deg) of the requested subgoal")

    # ---- planar skills (pull, push)
    max_tilt_deg: float = Field(5.0, description="planar skills: largest out-of-plane rotation of T_o accepted")
    max_lift: float = Field(0.01, description="m, planar skills: largest vertical motion of T_o accepted")


#: The defaults every palm skill accepts (:class:`PalmSkillSettings` as a dict).
COMMON_SETTINGS: dict[str, Any] = PalmSkillSettings().model_dump()


# ---------------------------------------------------------------------- contact refinement


#: KD-trees of dense clouds, kept per observed object (in its root frame) so that refining
#: contacts on a moved node cloud does not rebuild the tree.
_TREES: RootCache[cKDTree] = RootCache(8)


#: The planar faces of dense clouds (:func:`~rpo_framework.geometry.cloud_faces`, root frame),
#: kept per observed object like the trees.
_FACES: RootCache[list[Plane]] = RootCache(8)


def _line_coordinates(points: np.ndarray, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth along the unit ``d`` from ``o`` and distance from the line ``o + s d`` of
    each of ``points`` (N, 3)."""
    rel = points - o
    depth = rel @ d
    return depth, np.linalg.norm(rel - np.outer(depth, d), axis=1)


def refine_onto_face(T_pc: np.ndarray, cloud: CloudState, max_dist: float = 0.03, max_offset: float = 0.01,
                     surface_radius: float = 0.01, max_deg: float = 25.0) -> np.ndarray | None:
    """Contact refinement onto a face of the cloud: the contact moves along the palm normal
    onto the planar face (:func:`~rpo_framework.geometry.cloud_faces`) that the palm faces
    (outward normal within ``max_deg`` of the palm's) and whose points the normal line meets
    (one within ``max_offset`` of where it crosses the plane, the crossing within
    ``max_dist`` of ``T_pc``), the nearest such crossing if several; orientation unchanged.
    Its depth is the median depth of that face's points within ``surface_radius`` of the
    line (the plane's own where fewer than three are). ``None`` when no face qualifies
    (objects that planes do not explain, contacts off every face): then
    :func:`refine_contact` applies.

    With depth noise this matters. The cloud point nearest the normal line can then be a
    noisy point of the next face: a palm meant for a side face 6 mm below the top edge
    snapped onto the top face's points 3 cm inside the side, and only the face's own
    points give its depth without the next face's."""
    faces = _FACES.get(cloud, cloud_faces)
    if not faces:
        return None
    T_inv = invert(cloud.T_from_root)
    o = transform_points(T_inv, T_pc[:3, 3])
    d = -(T_inv[:3, :3] @ T_pc[:3, 1])  # into the object, root frame
    P = _TREES.get(cloud, cKDTree).data  # the root points
    best = None
    for pl in faces:
        facing = -float(pl.normal @ d)  # cos of the angle between the face's and the palm's normals
        if facing < np.cos(np.radians(max_deg)):
            continue
        s = (float(pl.normal @ o) + pl.offset) / facing  # where the line crosses the plane
        if abs(s) > max_dist:
            continue
        depth, lateral = _line_coordinates(P[pl.indices], o, d)
        if lateral.min() > max_offset or (best is not None and abs(s) >= abs(best[0])):
            continue
        near = depth[lateral <= surface_radius]
        best = (s, float(np.median(near)) if len(near) >= 3 else s)
    if best is None:
        return None
    out = np.array(T_pc, float)
    out[:3, 3] = T_pc[:3, 3] - best[1] * T_pc[:3, 1]
    return out


def refine_contact(T_pc: np.ndarray, cloud: CloudState, max_dist: float = 0.03, step: float = 0.001,
                   max_offset: float = 0.01, surface_radius: float = 0.0, first_hit: float = 0.0) -> np.ndarray:
    """Paper appendix, "Contact Pose Refinement": search the line through ``T_pc`` along the
    palm normal (``max_dist`` either side, every ``step``) for the dense-cloud point closest
    to it and move the contact position there; the orientation is unchanged. When no cloud
    point comes within ``max_offset`` of the searched line the contact is left as it is
    (there is no surface along the normal to refine onto).

    With ``surface_radius`` > 0 the depth along the normal is the median depth of the cloud
    points within that distance of the line (a cylinder about it, within ``surface_radius``
    in depth of the found point, then of that median), not the found point's own: with depth
    noise the point nearest the line is off the surface by the noise (a few millimetres,
    towards the camera as often as away), which the press cannot make up: in pybullet a
    grasp that squeezes 1 mm deeper than planned already drags the object centimetres off its
    goal, and one that squeezes 1 mm less holds it only by the compliance. The cylinder,
    unlike a ball about the found point, does not lean towards that point's depth (on a face
    with 3 mm noise, 0.8 mm standard deviation against 1.1 mm). On a noise-free face every
    point of the cylinder has the found point's depth and nothing changes; within about
    5 mm of an edge the points of the next face pull the median in.

    With ``first_hit`` > 0 the found point is the first surface the palm meets on its way in:
    of the cloud points within ``first_hit`` of the line, the one least deep along the
    normal (the nearest-point rule only when there are none). Under depth noise the point
    nearest the line can be a point of the next face, centimetres further in: a learned palm
    meant for a side face a few millimetres below its top edge was refined 3 cm into the
    side, onto the top face's points, and the grasp lost the object. On a noise-free face
    both rules find the point where the line pierces it.

    Otherwise the same rule as :func:`rpo_framework.geometry.nearest_along_ray`, with the
    KD-tree cached per observed object."""
    P = cloud.points
    if P is None or len(P) == 0:
        return np.array(T_pc, float)
    tree, T_inv = _TREES.get(cloud, cKDTree), invert(cloud.T_from_root)
    t = np.arange(-max_dist, max_dist + step / 2, step)
    origin, direction = T_pc[:3, 3], -T_pc[:3, 1]
    samples = transform_points(T_inv, origin + t[:, None] * direction)
    dist, idx = tree.query(samples)
    out = np.array(T_pc, float)
    best = int(np.argmin(dist))
    found, hit = int(idx[best]), bool(dist[best] <= max_offset)
    if first_hit > 0:
        cand = np.unique(np.concatenate([np.asarray(n, int) for n in tree.query_ball_point(samples, first_hit)]))
        if len(cand):
            depth, lateral = _line_coordinates(tree.data[cand], samples[0], T_inv[:3, :3] @ direction)
            inside = lateral <= first_hit
            if inside.any():
                found, hit = int(cand[inside][np.argmin(depth[inside])]), True
    if hit:
        out[:3, 3] = P[found]
        if surface_radius > 0:
            out[:3, 3] += surface_depth(tree, found, origin, direction, T_inv,
                                        surface_radius, max_offset) * direction
    return out


def surface_depth(tree: cKDTree, found: int, origin: np.ndarray, direction: np.ndarray, T_inv: np.ndarray,
                  radius: float, max_offset: float) -> float:
    """Depth (m, along ``direction``, from the cloud point of index ``found``) of the surface
    the line ``origin + s * direction`` meets: the median over the cloud points within
    ``radius`` of the line and of the found point's depth (then of the median's)
    (:func:`refine_contact`). ``tree`` holds the cloud's root points, ``T_inv`` maps world to
    root."""
    d = T_inv[:3, :3] @ direction
    o = transform_points(T_inv, origin)
    f = tree.data[found]
    near = np.asarray(tree.query_ball_point(f, 2.0 * radius + max_offset), int)
    depth, lateral = _line_coordinates(tree.data[near], o, d)
    depth = depth[lateral <= radius]
    centre = float((f - o) @ d)
    for _ in range(2):
        sel = depth[np.abs(depth - centre) <= radius]
        if not len(sel):
            return 0.0
        centre = float(np.median(sel))
    return centre - float((f - o) @ d)


def antipodal_angles(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """How far two palm poses (normal: their y axes, pointing out of the faces they touch)
    are from an antipodal squeeze, in degrees: the angle between the normals and opposite
    directions, and the largest angle between the line through the palm centres and
    either normal (0, 0 for palms facing each other across the object on one line)."""
    n_a, n_b = T_a[:3, 1], T_b[:3, 1]
    line = T_a[:3, 3] - T_b[:3, 3]
    norm = float(np.linalg.norm(line))

    def angle(u: np.ndarray, v: np.ndarray) -> float:
        c = float(np.dot(u, v) / max(np.linalg.norm(u) * np.linalg.norm(v), 1e-12))
        return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
    if norm < 1e-9:
        return angle(n_a, -n_b), 180.0
    return angle(n_a, -n_b), max(angle(line, n_a), angle(line, -n_b))


# ------------------------------------------------------------------------------ the skill


class PalmSkill(Skill):
    """Base of the palm skills: phases, contact refinement, FeasibleMotion and execution.

    A subclass sets ``name``, ``arms``, ``subgoal_space``, ``default_preconditions``,
    optionally ``Settings`` (a subclass of its family's model, e.g. :class:`PalmSkillSettings`,
    with extra settings or new defaults of common ones) and implements
    :meth:`object_keyframes`. A plain ``SETTINGS`` dict of ``name: default`` still works as a
    shorthand: it extends the inherited model, each setting typed by its default.
    """

    name: ClassVar[str]
    arms: ClassVar[tuple[str, ...]]
    subgoal_space: ClassVar[str]
    default_preconditions: ClassVar[list[str]] = []
    Settings: ClassVar[type[PalmSkillSettings]] = PalmSkillSettings
    SETTINGS: ClassVar[dict[str, Any]] = {}

    def __init_subclass__(cls, **kwargs: Any):
        super().__init_subclass__(**kwargs)
        if cls.__dict__.get("SETTINGS"):
            cls.Settings = settings_from_defaults(f"{cls.__name__}Settings", cls.Settings, cls.SETTINGS)

    def __init__(self, **settings: Any):
        super().__init__(**settings)
        s = self.settings
        self.feasibility_settings = FeasibilitySettings(max_joint_jump=s["max_joint_jump"],
                                                        min_manipulability=s["min_manipulability"],
                                                        start_attempts=s["start_attempts"])
        self.transit = Transit(TransitSettings(speed=s["transit_speed"], timeout=s["transit_timeout"],
                                               attempts=s["transit_attempts"], check_step=s["transit_check_step"],
                                               via_back=s["transit_via_back"], via_up=s["transit_via_up"],
                                               dt=s["dt"]), name=self.name)

    # ------------------------------------------------------------------ subclass hooks

    @abc.abstractmethod
    def object_keyframes(self, T_o: np.ndarray, cloud: CloudState,
                         backend: Backend) -> list[tuple[str, np.ndarray, np.ndarray, bool]] | str:
        """The manipulation as keyframes of the object transform (from its start pose).

        Returns a list of ``(label, K_from, K_to, carried)``: consecutive phases from the
        identity to ``T_o``, interpolated about the centroid; ``carried`` marks phases in
        which the object is off its support (its clearance from surfaces is checked). A
        string instead is a reason why ``T_o`` cannot be done by this skill.
        """
        raise NotImplementedError

    def refuse_subgoal(self, T_o: np.ndarray, cloud: CloudState) -> str | None:
        """The reason :meth:`object_keyframes` gives for ``T_o``, or ``None``."""
        keyframes = self.object_keyframes(np.asarray(T_o, float), cloud, None)
        return keyframes if isinstance(keyframes, str) else None

    # ------------------------------------------------------------------ motion

    def press(self, robot: Robot, arm: str) -> float:
        """Commanded penetration (m) of ``arm``'s palm into the object: the wrist
        compliance's travel plus ``press_depth`` (just ``press_depth`` when
        ``press_through_compliance`` is off, as for pushing, where any press only moves
        the object). Within the travel the compliance only gives a weak (about 1 N)
        normal force spread unevenly over the pad, which does not hold the object in
        rotation; the last ``press_depth`` loads the contact through the arm itself."""
        if not self.settings["press_through_compliance"]:
            return float(self.settings["press_depth"])
        travel = self.settings["compliance_travel"]
        if travel < 0:
            travel = float(robot.compliance_travel(arm))
        return float(travel + self.settings["press_depth"])

    def contact_poses(self, params: SkillParams, cloud: CloudState) -> dict[str, np.ndarray] | str:
        """The (refined) contact pose of every arm, or a reason string."""
        missing = [a for a in self.arms if a not in params.T_pc]
        if missing:
            return f"no contact pose for arm(s) {', '.join(missing)}"
        out = {}
        for arm in self.arms:
            T = np.asarray(params.T_pc[arm], float)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                return f"contact pose of {arm} is not a finite 4x4 transform"
            if self.settings["refine_contacts"]:
                face = None
                if self.settings["refine_on_faces"]:
                    face = refine_onto_face(T, cloud, self.settings["refine_max_dist"],
                                            max_offset=self.settings["refine_max_offset"],
                                            surface_radius=self.settings["refine_surface_radius"],
                                            max_deg=self.settings["refine_face_deg"])
                T = face if face is not None else refine_contact(
                    T, cloud, self.settings["refine_max_dist"], max_offset=self.settings["refine_max_offset"],
                    surface_radius=self.settings["refine_surface_radius"],
                    first_hit=self.settings["refine_first_hit"])
            out[arm] = T
        return out

    def plan_motion(self, params: SkillParams, cloud: CloudState, backend: Backend,
                    object_pose: np.ndarray | None = None, carry_shift: Any = None) -> CartesianMotion | str:
        """The sparse Cartesian motion of the skill (not yet checked), or a reason string.

        ``object_pose`` is the object's world pose that matches ``cloud``; by default the
        cloud is taken to be the backend's current object moved by ``cloud.T_from_root``
        (the planner's search nodes), which is right during planning. ``carry_shift``
        moves the carried phases by a world translation (:func:`shift_carried`).
        """
        s = self.settings
        robot = backend.robot
        if object_pose is None:
            object_pose = np.asarray(cloud.T_from_root, float) @ backend.object_pose()
        T_o = np.asarray(params.T_o, float)
        if T_o.shape != (4, 4) or not np.all(np.isfinite(T_o)):
            return "subgoal T_o is not a finite 4x4 transform"
        contacts = self.contact_poses(params, cloud)
        if isinstance(contacts, str):
            return contacts
        keyframes = self.object_keyframes(T_o, cloud, backend)
        if isinstance(keyframes, str):
            return keyframes
        if carry_shift is not None and np.any(carry_shift):
            keyframes = shift_carried(keyframes, carry_shift)
        step, ang = s["check_step"], np.radians(s["check_angle_deg"])
        center = cloud.points.mean(axis=0)
        press = {a: self.press(robot, a) for a in self.arms}
        pressed = {a: along_normal(T, -press[a]) for a, T in contacts.items()}
        allow = tuple((palm_name(a), "object") for a in self.arms)
        lever = max(float(np.linalg.norm(T[:3, 3] - center)) for T in pressed.values())

        def seg(label, palm, **kw) -> MotionSegment:
            return MotionSegment(label=label, palm=palm, allow=allow, **kw)

        def straight(A: dict, B: dict, step: float = step) -> dict:
            n = max(steps_between(A[a], B[a], step, ang) for a in self.arms)
            return {a: interpolate_poses(A[a], B[a], n) for a in self.arms}

        # Approach and release are short moves along the palm normal: FeasibleMotion solves
        # their ends (the joint path between is collision-checked); execution solves them
        # densely like every other phase.
        line = s["approach_check_step"]

        pre = {a: along_normal(T, s["approach_distance"]) for a, T in contacts.items()}
        segments = [
            seg("approach", straight(pre, contacts, line), free_ends=(0,), speed=s["approach_speed"]),
            seg("press", straight(contacts, pressed, line), speed=s["press_speed"]),
        ]
        K_last = np.eye(4)
        for label, K_a, K_b, carried in keyframes:
            ca, cb = K_a[:3, :3] @ center + K_a[:3, 3], K_b[:3, :3] @ center + K_b[:3, 3]
            a = geodesic_angle(K_a[:3, :3], K_b[:3, :3])
            n = max(1, int(np.ceil(max(np.linalg.norm(cb - ca) / step, a / ang, a * lever / step) - 1e-9)))
            Ks = object_frame_path(K_a, K_b, center, np.linspace(0.0, 1.0, n + 1))
            palm = {arm: Ks @ pressed[arm] for arm in self.arms}
            segments.append(seg(label, palm, object_poses=Ks @ object_pose, in_contact=True,
                                check_object_clearance=carried, speed=s["speed"], angular_speed=s["angular_speed"]))
            K_last = K_b
        goal_seg = len(segments) - 1
        final = {a: K_last @ pressed[a] for a in self.arms}
        back = {a: along_normal(T, press[a] + s["retreat_distance"]) for a, T in final.items()}
        rel = straight(final, back, line)
        segments.append(seg("release", rel, free_ends=(len(rel[self.arms[0]]) - 1,), speed=s["approach_speed"]))
        q_rest = np.asarray(robot.home(), float)
        return CartesianMotion(skill=self.name, arms=tuple(self.arms), q_rest=q_rest, segments=segments,
                               start_segment=1, goal_index=(goal_seg, segments[goal_seg].n_waypoints - 1),
                               object_pose=np.asarray(object_pose, float), cloud_points=cloud.points_ds,
                               T_o=T_o, T_pc=contacts, target_surface=params.target_surface,
                               # the palms touch the object from the press to the release
                               info={"center": center, "touching": tuple(sg.label for sg in segments[1:-1]),
                                     "carry_shift": [float(v) for v in carry_shift]
                                     if carry_shift is not None and np.any(carry_shift) else None})

    # ------------------------------------------------------------------ FeasibleMotion

    def feasible(self, params: SkillParams, cloud: CloudState, backend: Backend,
                 object_pose: np.ndarray | None = None) -> Feasibility:
        """Two-stage FeasibleMotion (see :mod:`rpo_framework.feasibility`); the result's
        ``motion`` is the checked :class:`CartesianMotion` with its joint solution. Each of
        :meth:`carry_shifts` is tried in order until one is feasible; a rejection gives the
        first one's reason (the unshifted motion's)."""
        first = None
        for shift in self.carry_shifts():
            motion = self.plan_motion(params, cloud, backend, object_pose, carry_shift=shift)
            if isinstance(motion, str):
                return Feasibility.failure(FailureMode.INFEASIBLE_PATH, motion, stage=1)
            feas = check_motion(motion, backend, self.feasibility_settings)
            if feas.ok:
                return feas
            if first is None:
                first = feas
        return first

    def carry_shifts(self) -> list[Any]:
        """World translations of the carried phases that :meth:`feasible` tries, in order:
        none for skills that do not lift (see :class:`LiftPalmSkill`)."""
        return [None]

    # ------------------------------------------------------------------ execution

    def execute(self, params: SkillParams, cloud: CloudState, backend: Backend,
                feasibility: Feasibility | None = None) -> ExecutionResult:
        """Run the skill in physics and measure what it did.

        Reuses ``feasibility.motion`` when it is a checked motion of this skill; otherwise
        the motion is planned and checked now against the world as it is (the cloud is
        taken to show the object where it is now).
        """
        s = self.settings
        t0 = time.perf_counter()
        motion = getattr(feasibility, "motion", None) if feasibility is not None and feasibility.ok else None
        if not isinstance(motion, CartesianMotion) or motion.skill != self.name or motion.segments[0].q is None:
            feas = self.feasible(params, cloud, backend, object_pose=backend.object_pose())
            if not feas.ok:
                return ExecutionResult(ok=False, contact_kept=False, reason=f"infeasible: {feas.reason}",
                                       info={"mode": feas.mode.value if feas.mode else None})
            motion = feas.motion
        robot = backend.robot
        T_before = backend.object_pose()
        touching = set(motion.info.get("touching", ()))
        info: dict[str, Any] = {"phases": {}, "carry_shift": motion.info.get("carry_shift"), "segments": [
            {"label": sg.label, "in_contact": bool(sg.in_contact), "touching": sg.label in touching}
            for sg in motion.segments]}

        # transit to the pre-contact configuration (arms the skill does not use go home)
        reason = self.transit.move(backend, motion.first_configuration(), info, "transit")
        if reason:
            return ExecutionResult(ok=False, object_pose_before=T_before, object_pose_after=backend.object_pose(),
                                   contact_kept=False, reason=reason, info=info)

        # the skill's own phases
        counts: dict[str, list[int]] = {a: [] for a in self.arms}
        guard = GuardedPress(backend, robot, self.arms, s) if s["guarded_press"] else None
        for seg in motion.segments:
            q = self._densify(robot, seg)
            ts = time.perf_counter()
            label = f"{self.name}:{seg.label}"
            if guard is not None and seg.label == "approach":
                guard.approach(q, label)
            elif guard is not None and seg.label == "press":
                guard.press(q, label)
            else:
                if guard is not None:
                    q = np.array([guard.shift(row, guard.offset) for row in q])
                self._run_phase(backend, seg, q, label, counts)
            info["phases"][seg.label] = round(time.perf_counter() - ts, 4)
        contact_ok = all(c > 0 for arm in self.arms for c in counts[arm])

        # retract (the object is released: failing to get home is not a skill failure)
        if s["return_home"]:
            reason = self.transit.move(backend, np.asarray(robot.home(), float), info, "retract")
            if reason:
                info["retract"] = reason
        if s["settle_s"] > 0:
            backend.step(s["settle_s"])
        T_after = backend.object_pose()
        achieved = T_after @ invert(T_before)
        cm, deg = pose_error(T_after, motion.T_o @ T_before)
        ok = cm <= s["success_cm"] and deg <= s["success_deg"]
        if guard is not None:
            info["guarded_press"] = guard.info()
        info.update(contact_counts=counts, wall_s=round(time.perf_counter() - t0, 3),
                    T_pc_refined={a: T.tolist() for a, T in motion.T_pc.items()})
        reason = "" if ok else f"pose error {cm:.1f} cm / {deg:.1f} deg" + ("" if contact_ok else " (contact lost)")
        return ExecutionResult(ok=ok, object_pose_before=T_before, object_pose_after=T_after, achieved_T_o=achieved,
                               error_cm=cm, error_deg=deg, contact_kept=contact_ok, reason=reason, info=info)

    def _run_phase(self, backend: Backend, seg: MotionSegment, q: np.ndarray, label: str,
                   counts: dict[str, list[int]]) -> None:
        """Execute one phase's joint rows; a phase in contact runs in chunks of
        ``monitor_dt``, each palm's contacts with the object counted after each."""
        s = self.settings
        if not seg.in_contact:
            backend.execute(JointTrajectory(q=q, dt=s["dt"], label=label))
            return
        n_chunk = max(1, int(round(s["monitor_dt"] / s["dt"])))
        for k in range(0, len(q) - 1, n_chunk):
            backend.execute(JointTrajectory(q=q[k:k + n_chunk + 1], dt=s["dt"], label=label))
            for arm in self.arms:
                counts[arm].append(int(backend.contacts(palm_name(arm), "object")))

    def _densify(self, robot: Robot, seg: MotionSegment) -> np.ndarray:
        """Joint trajectory of a checked segment at the execution rate.

        Between checked waypoints the palm poses are interpolated every ``exec_step`` /
        ``exec_angle_deg`` and solved by IK seeded from the joint-space interpolation
        (falling back to that interpolation where IK fails or jumps); the result is then
        resampled in time so that palms move at the segment's speed.
        """
        s = self.settings
        step, ang = s["exec_step"], np.radians(s["exec_angle_deg"])
        Q = seg.q
        rows = [Q[0]]
        times = [0.0]
        for k in range(len(Q) - 1):
            n = max(steps_between(seg.palm[a][k], seg.palm[a][k + 1], step, ang) for a in self.arms)
            poses = {a: interpolate_poses(seg.palm[a][k], seg.palm[a][k + 1], n) for a in self.arms}
            dur = max(max(float(np.linalg.norm(seg.palm[a][k + 1][:3, 3] - seg.palm[a][k][:3, 3])) / seg.speed,
                          geodesic_angle(seg.palm[a][k][:3, :3], seg.palm[a][k + 1][:3, :3]) / seg.angular_speed)
                      for a in self.arms)
            for j in range(1, n + 1):
                f = j / n
                q_lin = (1 - f) * Q[k] + f * Q[k + 1]
                q = q_lin.copy()
                if j < n:
                    for a in self.arms:
                        sl = robot.arm_slice(a)
                        sol = robot.ik(a, poses[a][j], rows[-1][sl])
                        if sol is not None and np.max(np.abs(sol - q_lin[sl])) < EXEC_JUMP:
                            q[sl] = sol
                rows.append(q)
                times.append(times[-1] + dur / n)
        rows = np.asarray(rows)
        times = np.asarray(times)
        total = times[-1]
        n_out = max(1, int(np.ceil(total / s["dt"] - 1e-9)))
        t_out = np.linspace(0.0, total, n_out + 1)
        return np.column_stack([np.interp(t_out, times, rows[:, j]) for j in range(rows.shape[1])])


# ----------------------------------------------------------------------- skill families


class PlanarPalmSkill(PalmSkill):
    """Skills that move the object in SE(2) on its support (pull, push): one manipulation
    phase, a straight line of the centroid and a yaw rotation about it. A subgoal with more
    than ``max_tilt_deg`` of tilt or ``max_lift`` of vertical motion is refused; smaller
    out-of-plane parts are dropped (the object stays on its surface)."""

    subgoal_space = "SE2"

    def object_keyframes(self, T_o, cloud, backend):
        c = cloud.points.mean(axis=0)
        tilt = np.degrees(np.arccos(np.clip(T_o[2, 2], -1.0, 1.0)))
        lift = abs(float((T_o[:3, :3] @ c + T_o[:3, 3])[2] - c[2]))
        if tilt > self.settings["max_tilt_deg"] or lift > self.settings["max_lift"]:
            return f"subgoal is not planar (tilt {tilt:.1f} deg, vertical {100 * lift:.1f} cm)"
        return [("manipulate", np.eye(4), planar_about(T_o, c), False)]


class LiftSkillSettings(PalmSkillSettings):
    """The palm skills' settings and the carrying height of the skills that lift (see
    :class:`LiftPalmSkill`)."""

    lift_height: float = Field(0.05, description="m the carrying height is above the higher of start and goal")
    carry_clearance: float = Field(0.02, description="m the rotating object keeps above its start and goal supports")
    carry_offsets: list[tuple[float, float, float]] = Field(
        [(0.0, 0.0, 0.0)],
        description="m: world shifts of the carry tried in order until one is feasible, e.g. [[0, 0, 0], "
                    "[0, 0.1, 0], [0, -0.1, 0], [0, 0, 0.08]] (more grasp-reorients feasible, fewer of them "
                    "executed well: docs/architecture.md); the default is the straight carry only")
    antipodal_max_deg: float = Field(
        180.0, gt=0.0, le=180.0,
        description="deg: a two-palm squeeze is rejected when the palms' normals are further than this from "
                    "opposite, or the line between the palm centres is further than this from either normal "
                    "(180, the default: no check; 10 was measured in docs/architecture.md)")


class LiftPalmSkill(PalmSkill):
    """Skills that carry the object in SE(3) (grasp-reorient, pick-place): lift it
    vertically, carry it at a common height while rotating it about its centroid, and
    lower it onto its goal. The carrying height is ``lift_height`` above the higher of the
    start and goal, raised until the rotating object keeps ``carry_clearance`` above both
    its start and goal support heights."""

    subgoal_space = "SE3"
    Settings = LiftSkillSettings

    def carry_shifts(self) -> list[Any]:
        return list(self.settings["carry_offsets"]) or [None]

    def contact_poses(self, params: SkillParams, cloud: CloudState) -> dict[str, np.ndarray] | str:
        """The refined contacts, or a reason when two palms do not squeeze antipodally
        (see the ``antipodal_max_deg`` setting)."""
        contacts = super().contact_poses(params, cloud)
        limit = float(self.settings["antipodal_max_deg"])
        if isinstance(contacts, str) or len(contacts) != 2 or limit >= 180.0:
            return contacts
        off = antipodal_angles(*contacts.values())
        if max(off) > limit:
            return (f"palms not antipodal: normals {off[0]:.0f} deg from opposite, centre line "
                    f"{off[1]:.0f} deg off a normal (antipodal_max_deg {limit:g})")
        return contacts

    def object_keyframes(self, T_o, cloud, backend):
        s = self.settings
        P = cloud.points_ds if len(cloud.points_ds) else cloud.points
        c = cloud.points.mean(axis=0)
        cg = T_o[:3, :3] @ c + T_o[:3, 3]
        floor = max(float(P[:, 2].min()), float(transform_points(T_o, P)[:, 2].min()))
        z_carry = max(c[2], cg[2]) + s["lift_height"]
        # lowest point of the object while it rotates at the carrying height
        rel = P - c
        ss = np.linspace(0.0, 1.0, 21)
        rots = slerp_rotations(np.eye(3), T_o[:3, :3], ss)
        low = float(np.min(np.einsum("nij,pj->npi", rots, rel)[..., 2]))
        z_carry = max(z_carry, floor + s["carry_clearance"] - low)
        L = make_transform(p=[0.0, 0.0, z_carry - c[2]])
        A = make_transform(p=[0.0, 0.0, z_carry - cg[2]]) @ T_o
        return [("lift", np.eye(4), L, False), ("carry", L, A, True), ("place", A, T_o, False)]
