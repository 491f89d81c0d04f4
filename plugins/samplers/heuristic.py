"""The ``heuristic`` sampler: the paper's hand-designed baseline (appendix, "Baseline
Uniform Sampler Heuristics"), working on any segmented cloud.

Settings: :class:`HeuristicSettings`, each with its default and meaning; the notes below
say where each one acts.

* pull / push: normals are estimated on the cloud. A pull contact is a point whose normal
  is within ``top_normal_deg`` of +z, the palm facing down with a random in-plane angle; a
  push contact is a point on a side face (normal near horizontal), the palm facing it with
  its front pointing down. The subgoal is a random SE(2) move about the cloud's centroid
  that keeps the object on its surface (a push moves the object away from the palm): a
  pull's target is absolute, the centroid anywhere in ``workspace`` on the surface, turned
  by any yaw (``max_rotation_deg``, default the full circle).
* two-palm skills with planar subgoals (e.g. a lift-and-turn): antipodal contacts as
  below on the faces that are neither down nor up, and a random SE(2) move.
* grasp-reorient / pick-place: normals and planes are estimated *once per observed object*
  and moved with the cloud (``CloudState.T_from_root``) during planning. A plane is sampled
  and ``T_o`` solved by registering it onto the target surface's cloud with ICP, starting
  from the rotation that turns the plane's normal down and a sampled planar position (a
  single plane cannot fix in-plane sliding, so the planar translation of the result is the
  sampled one). The face the object rests on is never seen (the cameras look down at the
  table), so it is the unseen face at the bottom: a side plane put down is a 90 degree
  turn, the top plane (opposite the resting face) a 180 degree flip about the grasp axis
  (drawn with weight ``flip_weight`` against 1 for each side plane); a grasp-reorient may
  also keep the face that is down (``keep_weight``): a lift and re-place with a yaw, the way
  to a symmetric object's opposite-face goal when a later step finishes it. The plane put down and
  its opposite are dropped, and points below a height threshold; antipodal point pairs are
  sampled on what remains (either side pair alike with ``grasp_axis_power`` 0), palms
  aligned to the normals, each with an in-plane angle from ``palm_angles`` equal steps of
  the full circle that keeps the palm clear of the surfaces at the start and the goal;
  FeasibleMotion decides the rest.
* Clouds that planes do not explain (cylinders, bottles) are replaced by their oriented
  bounding box, as in the paper.

Contact poses are tip-frame poses: ``T_pc[:3, 1]`` is the outward normal of the touched
face (the gel pad's normal ``-y`` points into the object) and ``T_pc[:3, 2]`` the palm's
front direction.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from rpo_framework import hookimpl
from rpo_framework.cloud_cache import RootCache
from rpo_framework.errors import RpoError
from rpo_framework.geometry import (ObjectSurface, icp, make_transform, object_surface,
                                    rotation_about, rotation_between, transform_points, transform_vectors)
from rpo_framework.geometry.pointcloud import Plane, opposite_plane
from rpo_framework.interfaces import CloudState, SampleContext, Sampler, Skill, SkillParams
from rpo_framework.robot import in_plane_fronts, palm_frame, palms_clear
from rpo_framework.settings import PluginSettings


class HeuristicSettings(PluginSettings):
    """The heuristic sampler's settings (see the module notes for what each governs)."""

    max_translation: float = Field(0.15, description="m, push subgoals (and pulls with pull_target 'relative')")
    pull_target: Literal["absolute", "relative"] = Field(
        "absolute", description="pulls: 'absolute' (anywhere in workspace) or 'relative' (max_translation)")
    workspace: list[list[float]] = Field([[0.22, 0.55], [-0.35, 0.35]],
                                         description="x and y ranges of absolute pull targets")
    max_rotation_deg: float = Field(180.0, description="planar subgoals: largest yaw (180: the full circle)")
    edge_margin: float = Field(0.08, description="m, keep the moved centroid this far inside the surface")
    top_normal_deg: float = 20.0
    pull_heading_deg: float = Field(90.0, description="spread of the pulling palm's front about the arm's heading")
    side_normal_deg: float = 20.0
    min_contact_height: float = Field(0.015, description="m above the surface for grasp contacts")
    antipodal_deg: float = 15.0
    grasp_attempts: int = Field(60, description="antipodal pairs tried per proposal")
    grasp_axis_power: float = Field(
        0.0, description="grasp axis drawn with weight |axis . y|^power (0: either pair alike)")
    flip_weight: float = Field(
        1.0, description="grasp-reorient: weight of the 180 degree flip against 1 per side face")
    keep_weight: float = Field(
        1.0, description="grasp-reorient: weight of keeping the face that is down (a lift and re-place)")
    antipodal_line_dist: float = 0.01
    palm_angles: int = Field(
        24, description="in-plane palm angles tried per contact pair, equal steps of the full circle")
    palm_clearance: float = Field(0.005, description="m, lowest palm corner above the surface at start and goal")
    place_yaw_deg: float = Field(30.0, description="random yaw added to a placement (palms stay on their side)")
    place_radius: float = Field(0.08, description="m, grasp-reorient: where to put the object relative to now")
    plane_fit_min: float = Field(0.85, description="fraction of points planes must explain, else use the OBB")


#: |normal z| above which a plane faces up (the top) or down, not sideways.
_UP = 0.7


def _in_plane_direction(normal: np.ndarray, rng: np.random.Generator, max_deg: float) -> np.ndarray:
    """A unit vector orthogonal to ``normal`` within ``max_deg`` of the most downward one."""
    down = np.array([0.0, 0.0, -1.0])
    d = down - normal * (down @ normal)
    if np.linalg.norm(d) < 1e-6:  # normal is vertical: any horizontal direction
        d = np.array([1.0, 0.0, 0.0])
    d /= np.linalg.norm(d)
    ang = np.radians(rng.uniform(-max_deg, max_deg))
    return rotation_about(normal, ang) @ d


def _face_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two orthonormal vectors spanning the plane orthogonal to ``normal``."""
    a = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(normal, a)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


class HeuristicSampler(Sampler):
    """Hand-designed baseline sampler for pull, push, grasp-reorient and pick-place."""

    name = "heuristic"

    Settings = HeuristicSettings

    def __init__(self, **settings):
        super().__init__(**settings)
        self._models: RootCache[ObjectSurface] = RootCache(8)  # one per observed object: the latest few

    # ---------------------------------------------------------------------- per-object model

    def _model(self, cloud: CloudState) -> ObjectSurface:
        return self._models.get(cloud, lambda root_points: object_surface(root_points, self.settings["plane_fit_min"]))

    # ---------------------------------------------------------------------------- sampling

    def sample(self, cloud: CloudState, skill: Skill, context: SampleContext, n: int) -> list[SkillParams]:
        out: list[SkillParams] = []
        if getattr(skill, "subgoal_space", "SE3") == "SE2" and len(skill.arms) == 1:
            for _ in range(n):
                p = self._planar(cloud, skill, context)
                if p is not None:
                    out.append(p)
            return out
        model = self._model(cloud)
        for _ in range(3 * n):  # a drawn plane may leave no good grasp: draw again
            p = self._reorient(cloud, model, skill, context)
            if p is not None:
                out.append(p)
                if len(out) == n:
                    break
        return out

    def _surface(self, context: SampleContext, name: str | None):
        name = name or "table"
        if name not in context.surfaces:
            raise RpoError(f"heuristic sampler: unknown surface {name!r}")
        return context.surfaces[name]

    def _planar(self, cloud: CloudState, skill: Skill, ctx: SampleContext) -> SkillParams | None:
        s, rng = self.settings, ctx.rng
        pts = cloud.points
        model = self._model(cloud)
        normals = transform_vectors(cloud.T_from_root, model.normals)
        pts_m = transform_points(cloud.T_from_root, model.points)
        arm = skill.arms[0]
        pull = skill.name.startswith("pull")
        if pull:
            ok = normals[:, 2] > np.cos(np.radians(s["top_normal_deg"]))
        else:
            ok = np.abs(normals[:, 2]) < np.sin(np.radians(s["side_normal_deg"]))
            # a palm pushes from its own side of the robot's workspace
            side = 1.0 if arm == "left" else -1.0
            ok &= (normals[:, 1] * side > -0.2)
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            return None
        i = rng.choice(idx)
        p, nrm = pts_m[i], normals[i]
        if pull:
            # a random in-plane angle within pull_heading_deg of the arm's natural heading
            heading = np.radians((60.0 if arm == "right" else -60.0) + rng.uniform(-1, 1) * s["pull_heading_deg"])
            R = palm_frame(np.array([0.0, 0.0, 1.0]), np.array([np.cos(heading), np.sin(heading), 0.0]))
        else:
            R = palm_frame(nrm, _in_plane_direction(nrm, rng, 10.0))
        T_pc = make_transform(R, p)
        surf = self._surface(ctx, ctx.target_surface)
        push_dir = None if pull else -nrm[:2] / max(np.linalg.norm(nrm[:2]), 1e-9)
        T_o = self._planar_move(pts.mean(0), surf, ctx, push_dir)
        if T_o is None:
            return None
        return SkillParams(T_o=T_o, T_pc={arm: T_pc}, target_surface=surf.name)

    def _planar_move(self, c: np.ndarray, surf, ctx: SampleContext, push_dir: np.ndarray | None) -> np.ndarray | None:
        """A random SE(2) move about the centroid ``c`` that keeps it on ``surf``; with a
        ``push_dir`` the move goes that way (a palm can push, not pull, an object)."""
        s, rng = self.settings, ctx.rng
        (x0, x1), (y0, y1) = s["workspace"]
        for _ in range(20):
            th = np.radians(rng.uniform(-s["max_rotation_deg"], s["max_rotation_deg"]))
            if push_dir is None and s["pull_target"] == "absolute":
                d = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)]) - c[:2]
            elif push_dir is None:
                d = rng.uniform(-s["max_translation"], s["max_translation"], 2)
            else:
                side = np.array([-push_dir[1], push_dir[0]])
                d = push_dir * rng.uniform(0.02, s["max_translation"]) + side * rng.uniform(-0.03, 0.03)
                th = np.radians(rng.uniform(-1, 1) * min(s["max_rotation_deg"], 18.0))
            if surf.contains_xy(c[:2] + d, margin=s["edge_margin"]):
                break
        else:
            return None
        return (make_transform(p=[c[0] + d[0], c[1] + d[1], 0.0]) @ make_transform(rotation_about([0, 0, 1], th))
                @ make_transform(p=[-c[0], -c[1], 0.0]))

    def _reorient(self, cloud: CloudState, model: ObjectSurface, skill: Skill, ctx: SampleContext) -> SkillParams | None:
        s, rng = self.settings, ctx.rng
        T_root = cloud.T_from_root
        pts = transform_points(T_root, model.points)
        planes = [pl.transformed(T_root) for pl in model.planes]
        surf_name = ctx.target_surface
        surf = self._surface(ctx, surf_name)
        target_pts = ctx.surface_points.get(surf_name)
        R, flip, keep = None, False, False  # a flip's rotation, drawn about its grasp axis
        if ctx.fixed_subgoal is not None:
            T_o = ctx.fixed_subgoal
            down = transform_vectors(T_o, np.array([pl.normal for pl in planes]))
            k = int(np.argmin(down[:, 2]))
        elif getattr(skill, "subgoal_space", "SE3") == "SE2":
            # two palms, planar subgoal: the face that is down stays down
            k = int(np.argmin([pl.normal[2] for pl in planes]))
            T_o = self._planar_move(pts.mean(0), surf, ctx, push_dir=None)
            if T_o is None:
                return None
        else:
            if skill.name == "pick_place" and cloud.surface != surf_name:
                # keep the face that is down now, move it onto another surface
                k = int(np.argmin([pl.normal[2] for pl in planes]))
            else:
                k, keep = self._face_to_put_down(planes, rng, keep_ok=skill.name == "grasp_reorient")
                if k is None:
                    return None
            flip = not keep and planes[k].normal[2] > _UP
            if flip:  # half a turn about a grasp axis: draw the axis (a side pair) first
                sides = [a for a in range(len(planes)) if abs(planes[a].normal[2]) <= _UP
                         and opposite_plane(planes, a) is not None]
                if not sides:
                    return None
                w = np.array([abs(planes[a].normal[1]) ** s["grasp_axis_power"] + 1e-3 for a in sides])
                flip_axis = sides[rng.choice(len(sides), p=w / w.sum())]
                R = rotation_about(planes[flip_axis].normal, np.pi)
            if keep:  # the top stays up: no plane to register onto the surface
                T_o = self._register_plane(pts, planes[k], surf, None, cloud, ctx, R=np.eye(3))
            else:
                T_o = self._register_plane(pts, planes[k], surf, target_pts, cloud, ctx, R=R)
            if T_o is None:
                return None
        # contacts: drop the registration plane, its opposite and low points; antipodal
        # pairs lie on two opposite faces of what remains
        j = opposite_plane(planes, k)
        base_z = pts[:, 2].min()
        high = pts[:, 2] > base_z + s["min_contact_height"]
        pairs = []
        for a in range(len(planes)):
            b = opposite_plane(planes, a)
            if a in (k, j) or b is None or b in (k, j):
                continue
            if abs(planes[a].normal[2]) > _UP:  # squeezing the top and bottom lifts nothing
                continue
            if R is not None and a not in (flip_axis, opposite_plane(planes, flip_axis)):
                continue
            ia, ib = planes[a].indices[high[planes[a].indices]], planes[b].indices[high[planes[b].indices]]
            if ia.size and ib.size:
                pairs.append((a, ia, ib))
        if not pairs:
            return None
        # prefer squeezing along the robot's left-right axis (the arms come from either side)
        w = np.array([abs(planes[a].normal[1]) ** s["grasp_axis_power"] + 1e-3 for a, _, _ in pairs])
        from_z = self._surface(ctx, cloud.surface or surf_name).top_z
        for _ in range(s["grasp_attempts"]):
            a, ia, ib = pairs[rng.choice(len(pairs), p=w / w.sum())]
            axis = planes[a].normal
            p1 = pts[rng.choice(ia)]
            v = pts[ib] - p1
            off_line = np.linalg.norm(v - np.outer(v @ axis, axis), axis=1)
            near = ib[off_line < s["antipodal_line_dist"]]
            if near.size == 0:
                continue
            p2 = pts[rng.choice(near)]
            left_first = axis[1] >= 0  # the left arm is on the +y side of the robot
            pl, nl, pr, nr = (p1, axis, p2, -axis) if left_first else (p2, -axis, p1, axis)
            T_pc = {}
            for arm, p, nrm in (("left", pl, nl), ("right", pr, nr)):
                # each palm's in-plane angle from a grid over the full circle (random phase and
                # order); the first whose palm clears the surfaces at the start and the goal
                fronts = in_plane_fronts(*_face_axes(nrm), int(s["palm_angles"]), rng)
                ok = np.flatnonzero(palms_clear(p, nrm, fronts, T_o, from_z + s["palm_clearance"],
                                                surf.top_z + s["palm_clearance"]))
                if ok.size:
                    T_pc[arm] = make_transform(palm_frame(nrm, fronts[ok[0]]), p)
            if len(T_pc) == 2:
                return SkillParams(T_o=T_o, T_pc=T_pc, target_surface=surf_name,
                                   info={"plane": k, "turn_deg": 0 if keep else 180 if flip else 90})
        return None

    def _face_to_put_down(self, planes: list[Plane], rng: np.random.Generator,
                          keep_ok: bool = False) -> tuple[int | None, bool]:
        """A plane of the cloud to put face down, and whether the turn keeps the face that is
        down: a side plane (a 90 degree turn, weight 1 each), the top one (a flip,
        ``flip_weight``) or, where ``keep_ok``, no turn (``keep_weight``; returned as the top
        plane with ``True``, so the grasp stays off the top and bottom). The face the object
        rests on is not a choice: no camera sees it, and a plane facing down (a cloud that
        shows it) is skipped too."""
        choices = [(i, False) for i, pl in enumerate(planes) if pl.normal[2] >= -_UP]
        w = [self.settings["flip_weight"] if planes[i].normal[2] > _UP else 1.0 for i, _ in choices]
        tops = [i for i, _ in choices if planes[i].normal[2] > _UP]
        if keep_ok and tops:
            choices.append((tops[0], True))
            w.append(self.settings["keep_weight"])
        w = np.asarray(w, float)
        if not choices or w.sum() <= 0:
            return None, False
        return choices[rng.choice(len(choices), p=w / w.sum())]

    def _register_plane(self, pts, plane: Plane, surf, target_pts, cloud: CloudState, ctx: SampleContext,
                        R: np.ndarray | None = None):
        """T_o that puts ``plane`` face down on ``surf``: analytic start (the rotation ``R``, by
        default the shortest one turning the plane's normal down), refined by ICP of the
        plane's points onto the surface cloud; the planar position is the sampled one."""
        s, rng = self.settings, ctx.rng
        c = pts.mean(0)
        # rotation turning the plane normal to -z, then a random yaw
        if R is None:
            R = rotation_between(plane.normal, [0.0, 0.0, -1.0])
        R = rotation_about([0, 0, 1], np.radians(rng.uniform(-1, 1) * s["place_yaw_deg"])) @ R
        if ctx.target_surface != (cloud.surface or "table"):  # onto another surface
            top = surf.top_frame()
            hx, hy = surf.size[0] / 2 - 0.05, surf.size[1] / 2 - 0.05
            xy = (top @ np.array([rng.uniform(-hx, hx), rng.uniform(-hy, hy), 0.0, 1.0]))[:2]
        else:
            r = s["place_radius"] * np.sqrt(rng.uniform())
            a = rng.uniform(-np.pi, np.pi)
            xy = c[:2] + r * np.array([np.cos(a), np.sin(a)])
        if not surf.contains_xy(xy, margin=0.03):
            return None
        moved = (R @ (pts - c).T).T
        z = surf.top_z - moved[:, 2].min()
        T0 = make_transform(p=[xy[0], xy[1], z]) @ make_transform(R) @ make_transform(p=-c)
        if target_pts is None or len(target_pts) < 10:
            return T0
        src = pts[plane.indices]
        local = target_pts[np.linalg.norm(target_pts[:, :2] - xy, axis=1) < 0.15]
        if len(local) < 10:
            return T0
        reg = icp(src, local, init=T0, max_correspondence_distance=0.01)
        T = reg.transform
        # keep the sampled planar position (ICP cannot fix in-plane sliding on a plane)
        new_c = T[:3, :3] @ c + T[:3, 3]
        T[:2, 3] += xy - new_c[:2]
        return T


@hookimpl
def rpo_register_samplers():
    return [HeuristicSampler]
