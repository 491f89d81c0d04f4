"""The ``oracle`` sampler: skill parameters from the *true* object geometry and pose.

This sampler is **privileged**: it reads the simulator's object pose
(``context.backend.object_pose()``) and the task's object shape (the backend's task,
``backend.task`` or the pybullet backend's ``_task``) instead of looking at the point cloud
alone. It is meant for self-supervised data generation, for testing skills and for the
skill benchmark, not as a baseline (the ``heuristic`` sampler is that).

Settings: :class:`OracleSettings`, each with its default and meaning; the notes below say
where each one acts.

The object is modelled by the bounding box of its shape in its body frame (exact for
cuboids); the pose of a search node is ``cloud.T_from_root @ backend.object_pose()`` (the
search starts from an observation of the world as it is). Without a task on the backend it
falls back to the oriented bounding box of the cloud.

Per skill (``n`` independent proposals per call):

* ``pull_*``: the palm on the top face, facing down, at a random point near the face's
  centre, its front at a random heading within ``pull_heading_deg`` of the arm's natural
  one (right arm: 60 degrees from +x towards +y, left arm: towards -y);
  the subgoal an absolute planar target: the centre anywhere in ``workspace`` on the
  surface (or, with ``max_translation`` set, within that distance of where it is), turned
  by a yaw within ``max_rotation_deg`` (default the full circle).
* ``push_*``: the palm on a random side face, front pointing down (within
  ``push_tilt_deg``), at a height between ``push_height_min`` above the surface and just
  below the top; the subgoal moves the object away from the palm (``push_min`` to
  ``push_max``) with a small sideways part and yaw.
* ``grasp_reorient``: a grasp axis through either pair of side faces (weighted by
  ``|axis . y|^grasp_axis_power``; 0, the default, weighs both alike), a turn about it
  putting another face down: +-90 degrees, or with probability ``flip_prob`` a 180 degree
  flip that puts the top face down, or with probability ``keep_prob`` none (the face that
  is down stays down: a lift and re-place, which a later step that needs the opposite face
  of a symmetric object can use in place of a flip); a random yaw and a place position in
  ``place_region``. The palms go on antipodal points of the two faces (left palm on the
  +y face, offsets up to ``grasp_inset`` of the half sizes). Each palm's in-plane angle
  (its front's direction in the face) is drawn from ``palm_angles`` equal steps of the
  full circle, at a random phase, keeping only angles whose palm clears the surface
  (``palm_clearance``) at the start and at the goal and, when the context has a backend
  (``reach_check``), whose tip pose the arm reaches collision-free by IK at both ends (the
  original system tried its 24 angles the same way, filtered by collision and motion
  checks). With a reach check, the angles are also tried through ``carry_check`` poses of
  the skill's own carry (its ``object_keyframes``), each palm's IK seeded from the pose
  before: the first angle whose arm follows them, no joint moving more than
  ``carry_jump`` between two, is taken; when none does, the first angle reached at both
  ends (``carry_fallback``; off, the contacts are redrawn). The check only orders the
  angles: on the skills benchmark's scenes it turned down more than half of the palms
  FeasibleMotion accepts (their carry is tracked from another IK branch), so as a filter
  it would narrow the data. A flip whose contacts fail in every draw (the palms cannot
  clear the surface or reach a half turn of this object) becomes a quarter turn or a keep,
  in their ratio (``flip_fallback``). ``front_max_deg`` (default 180: off) may still
  restrict the fronts to a cone about ``front_axis``.
* ``pick_place``: the same grasp (offsets up to ``pick_inset``) keeping the face that is
  down, a random yaw, and a position on the target surface (``context.target_surface``),
  or on the same surface within ``pick_radius`` of where it is, in ``pick_region``.

On the last step of a plan (``context.fixed_subgoal``) the subgoal is given and only
compatible contacts are drawn. ``SkillParams.mask`` marks the downsampled points that end
on the support surface.
"""

from __future__ import annotations

import itertools
from collections import Counter
from typing import Any

import numpy as np
from pydantic import Field

from rpo_framework import hookimpl
from rpo_framework.errors import RpoError
from rpo_framework.geometry import make_transform, oriented_bounding_box, rotation_about, rotation_between, transform_points
from rpo_framework.interfaces import CloudState, SampleContext, Sampler, Skill, SkillParams
from rpo_framework.kinematics import ik_candidates
from rpo_framework.motion.keyframes import object_frame_path
from rpo_framework.robot import in_plane_fronts, palm_frame, palms_clear
from rpo_framework.settings import PluginSettings


class OracleSettings(PluginSettings):
    """The oracle's settings (see the module notes for what each governs)."""

    max_translation: float | None = Field(
        None, description="m, pull subgoals: None = an absolute target anywhere in the workspace")
    max_rotation_deg: float = Field(180.0, description="pull subgoals: yaw of the move (180: the full circle)")
    edge_margin: float = Field(0.06, description="m, the moved centre stays this far inside its surface")
    contact_inset: float = Field(
        0.35, description="contact offsets from a face's centre, fraction of its half size")
    grasp_axis_power: float = Field(
        0.0, description="grasp axis choice weighted by |axis . y|^power (0: either side axis)")
    flip_prob: float = Field(0.15, description="grasp-reorient: share of 180 degree flips among the turns")
    keep_prob: float = Field(0.05, description="grasp-reorient: share of turns that keep the face that is down")
    flip_fallback: bool = Field(True, description="grasp-reorient: a flip whose contacts fail in every draw (the "
                                                  "palms cannot clear or reach a half turn of this object) is "
                                                  "proposed as another kind of turn instead of none")
    palm_angles: int = Field(24, description="grasps: in-plane palm angles tried, equal steps of the full circle")
    reach_check: bool = Field(
        True, description="grasps: keep angles whose tip poses the arm reaches (IK, collisions)")
    carry_check: int = Field(
        6, ge=0, description="grasps with a reach check: prefer palm angles the arm follows through this many "
                             "poses of the skill's carry (both ends included) by IK seeded from the last (0: no "
                             "preference)")
    carry_jump: float = Field(1.2, gt=0.0, description="rad: largest joint change between two of those poses")
    carry_fallback: bool = Field(True, description="when no angle's palm follows the carry, keep the first one "
                                                   "reached at both ends (the carry check then only orders the "
                                                   "angles); off: reject the contacts")
    carry_starts: int = Field(1, ge=1, description="IK solutions at the contact (nearest the home one first) the "
                                                   "carry is followed from; one that follows keeps the angle")
    grasp_inset: float = Field(
        0.7, description="the same for grasp-reorient contacts (drawn until the palms clear the surface)")
    pick_inset: float = Field(0.35, description="the same for pick-place contacts")
    pull_heading_deg: float = Field(60.0, description="spread of the pulling palm's front about the arm's heading")
    push_min: float = Field(0.03, description="m")
    push_max: float = Field(0.12, description="m")
    push_lateral: float = Field(0.02, description="m, sideways part of a push subgoal")
    push_rotation_deg: float = 10.0
    push_tilt_deg: float = Field(10.0, description="palm front from straight down")
    push_height_min: float = Field(0.03, description="m above the surface for the push contact")
    front_max_deg: float = Field(
        180.0, description="grasps: largest angle of a palm's front from front_axis (180: no cone)")
    front_axis: list[float] = Field([0.0, 0.0, -1.0])
    palm_clearance: float = Field(0.005, description="m, grasps: lowest palm corner above the surface")
    place_region: list[list[float]] = Field([[0.30, 0.45], [-0.10, 0.10]],
                                            description="grasp-reorient placement, x and y ranges")
    place_yaw_deg: float = 30.0
    pick_region: list[list[float]] = Field([[0.28, 0.50], [-0.15, 0.15]],
                                           description="pick-place goals on the same surface, x and y ranges")
    pick_radius: float = Field(0.12, description="m, pick-place goals on the same surface: at most this far")
    workspace: list[list[float]] = Field([[0.22, 0.55], [-0.35, 0.35]],
                                         description="x and y ranges where subgoals may put the object")
    attempts: int = Field(60, description="draws of a subgoal and contacts before a proposal is given up "
                                          "(grasps: until the palms clear and reach)")


class _Box:
    """The object's box at one pose: centre, axes (columns) and half extents, world frame."""

    def __init__(self, T_world: np.ndarray, center_b: np.ndarray, half: np.ndarray):
        self.T = np.asarray(T_world, float)
        self.R = self.T[:3, :3]
        self.center = self.T[:3, :3] @ center_b + self.T[:3, 3]
        self.half = np.asarray(half, float)

    def vertices(self) -> np.ndarray:
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        return self.center + (signs * self.half) @ self.R.T

    def up_axis(self) -> int:
        return int(np.argmax(np.abs(self.R[2, :])))

    def face(self, axis: int, sign: float) -> tuple[np.ndarray, np.ndarray]:
        """Outward normal and centre of the face ``sign * axis``."""
        n = sign * self.R[:, axis]
        return n, self.center + n * self.half[axis]


class OracleSampler(Sampler):
    """Privileged sampler on the true object box (see the module notes)."""

    name = "oracle"

    Settings = OracleSettings

    def __init__(self, **settings: Any):
        super().__init__(**settings)
        #: Why grasp contacts were redrawn, by check (a diagnostic for benchmarks).
        self.rejections: Counter = Counter()

    # ---------------------------------------------------------------------- geometry

    def _object(self, cloud: CloudState, context: SampleContext) -> _Box:
        backend = context.backend
        task = None
        if backend is not None:
            task = getattr(backend, "task", None) or getattr(backend, "_task", None)
        if backend is not None and task is not None:
            bounds = np.asarray(task.object.mesh.bounds, float)
            T_node = np.asarray(cloud.T_from_root, float) @ backend.object_pose()
            return _Box(T_node, bounds.mean(axis=0), (bounds[1] - bounds[0]) / 2)
        T_box, ext = oriented_bounding_box(cloud.points)  # no privileged state: the cloud's box
        return _Box(T_box, np.zeros(3), np.asarray(ext, float) / 2)

    def _surface(self, context: SampleContext, name: str | None):
        name = name or "table"
        surfaces = dict(context.surfaces or {})
        if not surfaces and context.backend is not None:
            surfaces = context.backend.surfaces()
        if name not in surfaces:
            raise RpoError(f"oracle sampler: unknown surface {name!r}")
        return surfaces[name]

    def _in_workspace(self, xy: np.ndarray, surf, margin: float | None = None) -> bool:
        (x0, x1), (y0, y1) = self.settings["workspace"]
        m = self.settings["edge_margin"] if margin is None else margin
        return bool(x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1 and surf.contains_xy(xy, margin=m))

    @staticmethod
    def _planar(center: np.ndarray, d_xy: np.ndarray, theta: float) -> np.ndarray:
        """Rotation ``theta`` about the vertical through ``center``, then ``d_xy``."""
        c = np.asarray(center, float)
        R = rotation_about([0, 0, 1], theta)
        return make_transform(R, c + [d_xy[0], d_xy[1], 0.0] - R @ c)

    # ---------------------------------------------------------------------- sampling

    def sample(self, cloud: CloudState, skill: Skill, context: SampleContext, n: int) -> list[SkillParams]:
        box = self._object(cloud, context)
        name = getattr(skill, "name", "")
        if name.startswith("pull"):
            draw = self._pull
        elif name.startswith("push"):
            draw = self._push
        elif getattr(skill, "subgoal_space", "SE3") == "SE3":
            draw = self._grasp
        else:
            raise RpoError(f"oracle sampler: no sampling rule for skill {name!r}")
        out = []
        for _ in range(n):
            p = draw(box, cloud, skill, context)
            if p is not None:
                out.append(p)
        return out

    def _params(self, T_o, T_pc, cloud: CloudState, surf, info: dict) -> SkillParams:
        moved = transform_points(T_o, cloud.points_ds)
        mask = moved[:, 2] < surf.top_z + 0.005
        return SkillParams(T_o=T_o, T_pc=T_pc, mask=mask, target_surface=surf.name, info={"sampler": "oracle", **info})

    def _offset(self, rng, box: _Box, axes: tuple[int, int], key: str = "contact_inset") -> np.ndarray:
        k = self.settings[key]
        return sum(rng.uniform(-k, k) * box.half[a] * box.R[:, a] for a in axes)

    def _pull(self, box: _Box, cloud: CloudState, skill: Skill, ctx: SampleContext) -> SkillParams | None:
        s, rng = self.settings, ctx.rng
        arm = skill.arms[0]
        surf = self._surface(ctx, cloud.surface)
        up = box.up_axis()
        n, c = box.face(up, float(np.sign(box.R[2, up])))
        others = tuple(a for a in range(3) if a != up)
        p = c + self._offset(rng, box, others)
        heading = np.radians(60.0 if arm == "right" else -60.0) + np.radians(rng.uniform(-1, 1) * s["pull_heading_deg"])
        R = palm_frame(n, np.array([np.cos(heading), np.sin(heading), 0.0]))
        T_pc = {arm: make_transform(R, p)}
        if ctx.fixed_subgoal is not None:
            return self._params(np.asarray(ctx.fixed_subgoal, float), T_pc, cloud, surf, {"face": "top"})
        (x0, x1), (y0, y1) = s["workspace"]
        for _ in range(s["attempts"]):
            if s["max_translation"] is None:  # an absolute target in the workspace
                d = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)]) - box.center[:2]
            else:
                r = s["max_translation"] * np.sqrt(rng.uniform())
                a = rng.uniform(-np.pi, np.pi)
                d = r * np.array([np.cos(a), np.sin(a)])
            if self._in_workspace(box.center[:2] + d, surf):
                th = np.radians(rng.uniform(-1, 1) * s["max_rotation_deg"])
                return self._params(self._planar(box.center, d, th), T_pc, cloud, surf, {"face": "top"})
        return None

    def _push(self, box: _Box, cloud: CloudState, skill: Skill, ctx: SampleContext) -> SkillParams | None:
        s, rng = self.settings, ctx.rng
        arm = skill.arms[0]
        surf = self._surface(ctx, cloud.surface)
        up = box.up_axis()
        sides = [(a, sg) for a in range(3) if a != up for sg in (-1.0, 1.0)]
        if ctx.fixed_subgoal is not None:  # the face that the motion pushes on
            move = (ctx.fixed_subgoal[:3, :3] @ box.center + ctx.fixed_subgoal[:3, 3] - box.center)[:2]
            sides = [min(sides, key=lambda f: float(box.face(*f)[0][:2] @ move))]
        axis, sign = sides[rng.integers(len(sides))]
        n, c = box.face(axis, sign)
        n = n.copy()
        n[2] = 0.0
        n /= np.linalg.norm(n)
        third = 3 - up - axis
        top_z = float(box.vertices()[:, 2].max())
        lo, hi = surf.top_z + s["push_height_min"], top_z - 0.008
        z = rng.uniform(lo, hi) if hi > lo else hi
        p = c + rng.uniform(-1, 1) * s["contact_inset"] * box.half[third] * box.R[:, third]
        p[2] = z
        down = rotation_about(n, np.radians(rng.uniform(-1, 1) * s["push_tilt_deg"])) @ np.array([0.0, 0.0, -1.0])
        T_pc = {arm: make_transform(palm_frame(n, down), p)}
        if ctx.fixed_subgoal is not None:
            return self._params(np.asarray(ctx.fixed_subgoal, float), T_pc, cloud, surf, {"face": int(axis)})
        push = -n[:2]
        side = np.array([-push[1], push[0]])
        for _ in range(s["attempts"]):
            d = push * rng.uniform(s["push_min"], s["push_max"]) + side * rng.uniform(-1, 1) * s["push_lateral"]
            if self._in_workspace(box.center[:2] + d, surf):
                th = np.radians(rng.uniform(-1, 1) * s["push_rotation_deg"])
                return self._params(self._planar(box.center, d, th), T_pc, cloud, surf, {"face": int(axis)})
        return None

    def _grasp(self, box: _Box, cloud: CloudState, skill: Skill, ctx: SampleContext) -> SkillParams | None:
        s, rng = self.settings, ctx.rng
        reorient = getattr(skill, "name", "") == "grasp_reorient"
        here = cloud.surface or "table"
        target = ctx.target_surface
        surf_from, surf_to = self._surface(ctx, here), self._surface(ctx, target)
        # the kind of turn is drawn once per proposal, not once per attempt: redrawing it when a
        # turn's contacts fail would favour the turns whose palms clear the surface most easily
        turn = self._turn_kind(rng) if reorient and ctx.fixed_subgoal is None else "none"
        params = self._grasp_draws(box, cloud, skill, ctx, turn, reorient, surf_from, surf_to, here != target)
        if params is None and turn == "flip" and s["flip_fallback"]:
            # no palm pair clears the surface and reaches a half turn of this object: the
            # kinematics do not allow the flip here, so the proposal is another kind of turn
            # (drawn in the ratio of keep_prob to the quarter turns)
            self.rejections["flip: no contacts in any draw, another turn proposed"] += 1
            turn = self._turn_kind(rng, flips=False)
            params = self._grasp_draws(box, cloud, skill, ctx, turn, reorient, surf_from, surf_to, here != target)
        return params

    def _grasp_draws(self, box: _Box, cloud: CloudState, skill: Skill, ctx: SampleContext, turn: str,
                     reorient: bool, surf_from, surf_to, new_surface: bool) -> SkillParams | None:
        """Up to ``attempts`` draws of a grasp axis, subgoal (a ``turn``) and contacts; the
        first whose palms clear and reach, or ``None``."""
        s, rng = self.settings, ctx.rng
        up = box.up_axis()
        for _ in range(s["attempts"]):
            if ctx.fixed_subgoal is not None:
                T_o = np.asarray(ctx.fixed_subgoal, float)
                # a grasp axis that is horizontal before and after; of two (a flip), the one
                # the turn keeps pointing most nearly the same way (the palms keep their sides)
                axis = min(range(3), key=lambda a: abs(box.R[2, a]) + abs((T_o[:3, :3] @ box.R[:, a])[2])
                           - 0.5 * float((T_o[:3, :3] @ box.R[:, a]) @ box.R[:, a]))
            else:
                horiz = [a for a in range(3) if a != up]
                w = np.array([abs(box.R[1, a]) for a in horiz]) ** s["grasp_axis_power"] + 1e-3
                axis = horiz[rng.choice(2, p=w / w.sum())]
                T_o = self._grasp_subgoal(box, axis, turn, reorient, surf_to, rng, new_surface)
                if T_o is None:
                    continue
            params = self._grasp_contacts(box, axis, T_o, cloud, surf_from, surf_to, rng, reorient, ctx, skill)
            if params is not None:
                if reorient:
                    params.info["turn"] = turn if ctx.fixed_subgoal is None else "fixed"
                return params
        return None

    def _turn_kind(self, rng, flips: bool = True) -> str:
        """``"flip"`` (``flip_prob``), ``"keep"`` (``keep_prob``) or ``"quarter"``; without
        ``flips``, keep or quarter in the same ratio."""
        s = self.settings
        flip = s["flip_prob"] if flips else 0.0
        u = rng.uniform() * (1.0 if flips else 1.0 - s["flip_prob"])
        return "flip" if u < flip else "keep" if u < flip + s["keep_prob"] else "quarter"

    def _grasp_subgoal(self, box: _Box, axis: int, turn: str, reorient: bool, surf, rng,
                       new_surface: bool) -> np.ndarray | None:
        s = self.settings
        if turn == "flip":  # half a turn about the grasp axis
            R_rel = rotation_about(box.R[:, axis], np.pi)
        elif turn == "quarter":  # a quarter turn about the grasp axis puts the third axis' face down
            third = 3 - box.up_axis() - axis
            down_face = float(rng.choice([-1.0, 1.0])) * box.R[:, third]
            R_rel = rotation_between(down_face, np.array([0.0, 0.0, -1.0]))
        else:  # keep the face that is down: the exact vertical alignment of it
            up = box.up_axis()
            down_face = -np.sign(box.R[2, up]) * box.R[:, up]
            R_rel = rotation_between(down_face, np.array([0.0, 0.0, -1.0]))
        R_rel = rotation_about([0, 0, 1], np.radians(rng.uniform(-1, 1) * s["place_yaw_deg"])) @ R_rel
        if reorient and not new_surface:
            (x0, x1), (y0, y1) = s["place_region"]
            xy = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            if not surf.contains_xy(xy, margin=s["edge_margin"]):
                return None
        elif new_surface:
            top = surf.top_frame()
            hx, hy = surf.size[0] / 2, surf.size[1] / 2
            xy = (top @ np.array([rng.uniform(-hx, hx), rng.uniform(-hy, hy), 0.0, 1.0]))[:2]
            if not self._in_workspace(xy, surf, margin=min(s["edge_margin"], 0.25 * min(hx, hy))):
                return None
        else:
            (x0, x1), (y0, y1) = s["pick_region"]
            r = s["pick_radius"] * np.sqrt(rng.uniform(0.05, 1.0))
            a = rng.uniform(-np.pi, np.pi)
            xy = box.center[:2] + r * np.array([np.cos(a), np.sin(a)])
            if not (x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1 and surf.contains_xy(xy, margin=s["edge_margin"])):
                return None
        verts = (box.vertices() - box.center) @ R_rel.T
        z = surf.top_z + 0.001 - verts[:, 2].min()
        c_new = np.array([xy[0], xy[1], z])
        return make_transform(R_rel, c_new - R_rel @ box.center)

    def _grasp_contacts(self, box: _Box, axis: int, T_o: np.ndarray, cloud: CloudState, surf_from, surf_to,
                        rng, reorient: bool, ctx: SampleContext, skill: Skill | None = None) -> SkillParams | None:
        s = self.settings
        n_plus = box.R[:, axis]
        left_sign = 1.0 if n_plus[1] >= 0 else -1.0
        others = tuple(a for a in range(3) if a != axis)
        u, v = box.R[:, others[0]], box.R[:, others[1]]
        k = s["grasp_inset" if reorient else "pick_inset"]
        carry = self._carry(skill, T_o, cloud, ctx) if s["carry_check"] and s["reach_check"] else None
        # antipodal: both contacts on one line along the grasp axis
        off = (rng.uniform(-k, k, 2) * box.half[list(others)]) @ np.stack([u, v])
        points = {"left": box.face(axis, left_sign)[1] + off, "right": box.face(axis, -left_sign)[1] + off}
        T_pc = {}
        for arm, sg in (("left", left_sign), ("right", -left_sign)):
            n = sg * n_plus
            poses = self._palm_poses(n, u, v, points[arm], T_o, surf_from, surf_to, rng)
            T = self._reachable(poses, arm, T_o, ctx, carry)
            if T is None:
                return None
            T_pc[arm] = T
        return self._params(T_o, T_pc, cloud, surf_to, {"grasp_axis": int(axis)})

    def _palm_poses(self, n, u, v, p, T_o, surf_from, surf_to, rng) -> list[np.ndarray]:
        """Tip poses at ``p`` on a face of normal ``n`` for ``palm_angles`` in-plane angles (a
        random phase, random order) whose palm clears both surfaces at the start and the goal."""
        s = self.settings
        fronts = in_plane_fronts(u, v, int(s["palm_angles"]), rng)
        ok = palms_clear(p, n, fronts, T_o, surf_from.top_z + s["palm_clearance"], surf_to.top_z + s["palm_clearance"])
        if s["front_max_deg"] < 180.0:
            pref = np.asarray(s["front_axis"], float)
            pref = pref / np.linalg.norm(pref)
            cos_max = np.cos(np.radians(s["front_max_deg"]))
            ok &= (fronts @ pref >= cos_max) & ((fronts @ T_o[:3, :3].T) @ pref >= cos_max)
        if not ok.any():
            self.rejections["palm clearance at the start or the goal"] += 1
        return [make_transform(palm_frame(n, fronts[i]), p) for i in np.flatnonzero(ok)]

    def _carry(self, skill: Skill | None, T_o: np.ndarray, cloud: CloudState, ctx: SampleContext) -> np.ndarray | None:
        """``carry_check`` object transforms along the skill's carried keyframe (evenly
        spaced, both ends included), or ``None`` when the skill carries nothing."""
        keyframes = getattr(skill, "object_keyframes", None)
        if keyframes is None or ctx.backend is None:
            return None
        kf = keyframes(T_o, cloud, ctx.backend)
        if isinstance(kf, str):
            return None
        center = cloud.points.mean(axis=0)
        for _label, K_a, K_b, carried in kf:
            if carried:
                return object_frame_path(K_a, K_b, center, np.linspace(0.0, 1.0, int(self.settings["carry_check"])))
        return None

    def _reachable(self, poses: list[np.ndarray], arm: str, T_o: np.ndarray, ctx: SampleContext,
                   carry: np.ndarray | None = None) -> np.ndarray | None:
        """The first tip pose the arm reaches collision-free at the start and after ``T_o``
        (IK with the other arm at home; without a backend, or with ``reach_check`` off, the
        first pose). Given ``carry`` (object transforms along the carry), the first of those
        the arm also follows through the carry (:meth:`_follows`), else, with
        ``carry_fallback``, the first reached at both ends."""
        if not poses:
            return None
        backend = ctx.backend
        if not self.settings["reach_check"] or backend is None:
            return poses[0]
        robot = backend.robot
        home = np.asarray(robot.home(), float)
        sl = robot.arm_slice(arm)
        # the furthest stage any pose reached names the rejection
        stages = ["no IK at the start or the goal", "the arm collides at the start or the goal",
                  "the palm cannot follow the carry"]
        worst, fallback = 0, None
        for T in poses:
            stage = self._reach_stage(robot, arm, sl, home, T, T_o, carry)
            if stage is None:
                return T
            if stage == 2 and fallback is None:
                fallback = T  # reached at both ends; the carry check found no way through
            worst = max(worst, stage)
        if fallback is not None and self.settings["carry_fallback"]:
            return fallback
        why = stages[worst]
        self.rejections[f"reach: {why}"] += 1
        return None

    def _reach_stage(self, robot, arm: str, sl: slice, home: np.ndarray, T: np.ndarray, T_o: np.ndarray,
                     carry: np.ndarray | None) -> int | None:
        """``None`` when the arm reaches tip pose ``T`` (and ``T_o @ T``) collision-free and
        follows it through ``carry``; else the stage that failed (0: IK, 1: collision, 2: carry)."""
        sols = []
        for target in (T, T_o @ T):
            q = robot.ik(arm, target, seed=home[sl])
            if q is None:
                return 0
            full = home.copy()
            full[sl] = q
            if robot.in_collision(full, check_object=False):
                return 1
            sols.append(q)
        if carry is not None:
            n = int(self.settings["carry_starts"])
            # the home-seeded solution, then global ones nearest it
            starts = itertools.islice(itertools.chain([sols[0]], itertools.islice(
                ik_candidates(robot, arm, T, sols[0], n), 1, None)), n)
            if not any(self._follows(robot, arm, T, q0, carry) for q0 in starts):
                return 2
        return None

    def _follows(self, robot, arm: str, T: np.ndarray, q0: np.ndarray, carry: np.ndarray) -> bool:
        """Whether IK from ``q0`` (the arm at tip pose ``T``) follows the palm through the
        object transforms ``carry``, each seeded from the last, within ``carry_jump``."""
        q_prev = q0
        for K in carry:
            q = robot.ik(arm, K @ T, seed=q_prev)
            if q is None or np.max(np.abs(q - q_prev)) > self.settings["carry_jump"]:
                return False
            q_prev = q
        return True


@hookimpl
def rpo_register_samplers():
    return [OracleSampler]
