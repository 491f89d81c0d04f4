"""The learned samplers ``gat_cvae`` and ``pointnet_cvae``: the paper's CVAE skill samplers
(:mod:`rpo_framework.learning.models`), one trained model per skill.

A call ``sample(cloud, skill, context, n)`` decodes ``n`` latents
``z ~ N(0, I)`` (a torch generator seeded from ``context.rng``) in one batched forward
pass on the cloud's ``points_ds`` (re-drawn from ``points`` when its size differs from
the model's), then:

* **contacts** -- the GAT models predict one contact pose per point; each proposal uses
  a randomly chosen one (paper, "CVAE Inference"; ``contact: mean`` averages them
  instead). Positions are predicted relative to the cloud's centroid and mapped back to
  the world frame.
* **pull / push** (``skill.subgoal_space == "SE2"``) -- the predicted subgoal, a motion
  about the centroid, projected to SE(2) with :func:`~rpo_framework.geometry.project_se2`.
* **grasp-reorient / pick-place** (SE(3)) with a mask model -- the predicted mask is
  thresholded and the masked points are registered with ICP onto the cloud of the target
  surface (``context.surface_points[context.target_surface]``, cropped
  around the predicted position), so any surface works (table or shelf). ICP starts from
  the predicted planar position with each initial rotation of ``icp_inits``: the paper's
  forward pi/2 pitch (about the world y axis through the centroid: the top tips towards
  +x), the predicted rotation, and the rotation turning the masked points' plane normal
  down; the result whose cloud penetrates the surface least and whose masked points lie
  closest to it is kept. A single plane cannot fix in-plane sliding, so the subgoal keeps
  the *predicted planar translation* and takes rotation and height from ICP. Without a
  surface cloud the subgoal is placed analytically on the surface's top face.
* ``joint_trans`` models on SE(3) skills use the predicted transform directly (the
  paper's ablation).
* On the final step (``context.fixed_subgoal`` set) only the contacts are used; the
  subgoal is the fixed one. The joint models tie contacts to the subgoal through the
  latent, so ``fixed_subgoal_oversample`` (8) times ``n`` latents are decoded and the ``n``
  whose own predicted subgoal is nearest the fixed one (rotation angle plus centroid
  distance per 5 cm) give the contacts: contacts for a reorientation about another axis
  rarely fit the required one.

Settings (all optional):

``variant``
    ``joint_mask`` (default), ``indep_mask`` or ``joint_trans`` (``gat_cvae`` only;
    ``pointnet_cvae`` always loads ``pointnet``).
``checkpoints``
    Where the trained models are: a models folder holding run folders
    ``<variant>/<skill>/`` (default :func:`rpo_framework.learning.default_models_dir`:
    ``$RPO_MODELS_DIR``, else ``models/`` at the root of the source checkout), or a
    mapping ``{skill: run folder or model card}`` (skills it does not name are looked up
    in the default folder). Relative paths are resolved against the working directory, or,
    where nothing is there, against the default models folder (``{grasp_reorient:
    wide/joint_mask/grasp_reorient}`` names ``models/wide/joint_mask/grasp_reorient``
    from anywhere).
    ``rpo train --skill S --model V`` writes to the default run folder of ``S``.
``mask_threshold`` (0.5), ``min_mask_points`` (6)
    Points with a predicted probability above the threshold form the mask; when fewer
    than ``min_mask_points`` do, the most probable ones are used.
``contact`` (``random``), ``icp_inits`` (``[pitch, predicted, mask_normal]``),
``icp_max_distance`` (0.02 m), ``icp_crop_radius`` (0.15 m).
``icp_accept`` (0.0)
    The initial rotations are tried in the order of their score before ICP (the score
    the result is kept by: the fraction of the cloud under the surface plus ten times the
    masked points' mean distance from it, in metres); the first whose registered score is
    at most ``icp_accept`` is kept without trying the others. At 0 every initial rotation is
    registered and the best kept. ``0.02`` (a 2 mm mean gap, nothing under the surface)
    registers 1.8 instead of 3 starts per proposal on average: about 4 ms less per batch
    of 15 (``benchmarks/sampler.py``), the same single-step grasp-reorient success within
    one trial (56 against 57 of 114), but a different subgoal for about a quarter of the
    proposals (another start that fits as well).
``align_contacts`` (``true``), ``align_max_deg`` (45), ``align_max_distance`` (0.01 m)
    Each predicted palm is turned, by the smallest rotation, so that its pad lies flat on
    the cloud's surface: its normal becomes the outward normal of the face point its normal
    line meets (searched 3 cm either side, as contact refinement does, on the object's
    surface model :func:`~rpo_framework.geometry.object_surface`: Open3D normals and
    segmented faces, once per observed object), when that point is within
    ``align_max_distance`` of the line and the turn is at most ``align_max_deg``; otherwise
    the palm stays as predicted. The network places contacts on the right faces, but its normals
    are off by several degrees (median 6 deg on pick-place data, up to 30 deg on objects
    larger than its data's), and a tilted flat palm touches a face with an edge: turn it off
    (``false``) for the paper's sampler as it is.
``settle_subgoals`` (``true``), ``settle_max_deg`` (15)
    A registered grasp-reorient / pick-place subgoal is turned, by the smallest rotation
    about the moved centroid, so that the face of the object's surface model it puts most
    nearly face-down lies exactly flat on the surface, and lowered or raised onto it, when
    that turn is at most ``settle_max_deg``; the planar position stays. ICP of a predicted
    mask leaves the object a few degrees off flat (the mask holds points of neighbouring
    faces), so the planned cloud after the step is tilted where the real object settles flat;
    the next step's contacts, planned on that cloud, then meet the real faces tilted (on
    ``tasks/grasp_pull.yaml`` the final pull slipped in 3 of 6 planner seeds without this and
    in none with it). ``false`` is the paper's sampler as it is. The result is in
    ``info["settled_deg"]``.
``latent_scale`` (``1.0``)
    Latents are drawn from ``N(0, s^2 I)`` with ``s = latent_scale``: the paper's prior at
    1; above 1 the proposals spread wider (a sampling temperature). One number for every
    skill, or a mapping ``{skill: s}`` (skills it does not name get 1), e.g.
    ``{pull_right: 3}`` (the pull tasks' setting): the trained pull models' subgoals spread
    about half as wide as their data's at 1.
``torch_threads`` (``1``)
    Intra-op threads for the forward pass (restored afterwards); ``None`` keeps torch's
    setting. One thread is somewhat slower on an idle machine (about 20 instead of 15 ms
    per 15 grasp-reorient proposals with ICP, ``benchmarks/sampler.py``) but does not stall
    when other processes compete for the cores: planning ``tasks/pull_grasp.yaml`` for 60 s
    beside a 2-worker ``rpo datagen`` drew 12,410 samples with one thread and 2,090 with
    torch's default of two (sampling took 11 s and 53 s of the minute).

Torch is imported on first use, so registering the plugin costs nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from rpo_framework import hookimpl
from rpo_framework.datagen.format import MASK_THRESHOLD
from rpo_framework.errors import RpoError
from rpo_framework.geometry import (as_registration_target, centered_features, downsample_uniform, from_pose7, icp, invert,
                                    make_transform, object_surface, project_se2, rotation_about, rotation_between,
                                    transform_points)
from rpo_framework.interfaces import CloudState, SampleContext, Sampler, Skill, SkillParams
from rpo_framework.learning import default_models_dir, default_run_dir

_ICP_INITS = ("pitch", "predicted", "mask_normal")
_SETTINGS: dict[str, Any] = {
    "variant": "joint_mask",
    "checkpoints": None,
    "mask_threshold": 0.5,
    "min_mask_points": 6,
    "contact": "random",
    "icp_inits": list(_ICP_INITS),
    "icp_max_distance": 0.02,
    "icp_crop_radius": 0.15,
    "icp_accept": 0.0,
    "settle_subgoals": True,
    "settle_max_deg": 15.0,
    "torch_threads": 1,
    "latent_scale": 1.0,
    "fixed_subgoal_oversample": 8,
    "align_contacts": True,
    "align_max_deg": 45.0,
    "align_max_distance": 0.01,
}
#: How far along a predicted palm's normal (either side) the face it aligns to is searched.
_ALIGN_SEARCH = 0.03
#: The paper's initial rotation: a forward pi/2 pitch about the world y axis.
_PITCH = rotation_about([0.0, 1.0, 0.0], np.pi / 2)
#: How far (m) ICP may move the masked points from their start, for cropping the surface.
_ICP_CROP_MARGIN = 0.03
#: Points more than this far below the surface count as penetrating it (ICP scoring).
_PENETRATION_TOL = 0.005


def _as_float(value: Any) -> float:
    """``value`` as a float, NaN (which fails every range check) when it is not a number."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def _translation(p) -> np.ndarray:
    return make_transform(p=np.asarray(p, float))


def _average_quaternion(q: np.ndarray) -> np.ndarray:
    """Rotation average of unit quaternions (P, 4): principal eigenvector of sum q q^T."""
    _, v = np.linalg.eigh(q.T @ q)
    return v[:, -1]


def _nearest_subgoals(T: np.ndarray, T_fixed: np.ndarray, c: np.ndarray, n: int) -> np.ndarray:
    """Indices of the ``n`` transforms of ``T`` (M, 4, 4) nearest ``T_fixed``: rotation
    angle (rad) plus the distance (per 5 cm) between where each puts the centroid ``c``."""
    R = np.einsum("mji,jk->mik", T[:, :3, :3], T_fixed[:3, :3])  # R_m^T R_fixed
    ang = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0))
    where = np.einsum("mij,j->mi", T[:, :3, :3], c) + T[:, :3, 3]
    dist = np.linalg.norm(where - (T_fixed[:3, :3] @ c + T_fixed[:3, 3]), axis=1)
    return np.argsort(ang + dist / 0.05, kind="stable")[:n]


class _CVAESampler(Sampler):
    """Shared machinery of the learned samplers (model loading, decoding, subgoals)."""

    name: ClassVar[str]
    variants: ClassVar[tuple[str, ...]]

    def __init__(self, **settings: Any):
        unknown = set(settings) - set(_SETTINGS)
        if unknown:
            raise RpoError(f"{self.name} sampler: unknown settings {sorted(unknown)}; known: {sorted(_SETTINGS)}")
        merged = {**_SETTINGS, "variant": self.variants[0], **settings}
        if merged["variant"] not in self.variants:
            raise RpoError(f"{self.name} sampler: variant must be one of {list(self.variants)}, "
                           f"got {merged['variant']!r}")
        if merged["contact"] not in ("random", "mean"):
            raise RpoError(f"{self.name} sampler: contact must be 'random' or 'mean', got {merged['contact']!r}")
        inits = list(merged["icp_inits"] or [])
        if not inits or any(i not in _ICP_INITS for i in inits):
            raise RpoError(f"{self.name} sampler: icp_inits must be a non-empty list of {list(_ICP_INITS)}")
        if not 0.0 < float(merged["mask_threshold"]) < 1.0:
            raise RpoError(f"{self.name} sampler: mask_threshold must be in (0, 1)")
        if not _as_float(merged["icp_accept"]) >= 0.0:
            raise RpoError(f"{self.name} sampler: icp_accept must be a number >= 0, got {merged['icp_accept']!r}")
        if not isinstance(merged["settle_subgoals"], bool):
            raise RpoError(f"{self.name} sampler: settle_subgoals must be true or false")
        if not 0.0 < float(merged["settle_max_deg"]) <= 90.0:
            raise RpoError(f"{self.name} sampler: settle_max_deg must be in (0, 90]")
        if int(merged["min_mask_points"]) < 3:
            raise RpoError(f"{self.name} sampler: min_mask_points must be at least 3")
        scales = merged["latent_scale"]
        for scale in (scales.values() if isinstance(scales, dict) else [scales]):
            if not 0.0 < _as_float(scale) <= 10.0:
                raise RpoError(f"{self.name} sampler: latent_scale must be a number in (0, 10] or a mapping "
                               f"skill -> such a number, got {merged['latent_scale']!r}")
        if not isinstance(merged["align_contacts"], bool):
            raise RpoError(f"{self.name} sampler: align_contacts must be true or false")
        if not 0.0 < float(merged["align_max_deg"]) <= 180.0 or not float(merged["align_max_distance"]) > 0.0:
            raise RpoError(f"{self.name} sampler: align_max_deg must be in (0, 180] and align_max_distance positive")
        if not isinstance(merged["fixed_subgoal_oversample"], int) or merged["fixed_subgoal_oversample"] < 1:
            raise RpoError(f"{self.name} sampler: fixed_subgoal_oversample must be a positive integer")
        threads = merged["torch_threads"]
        if threads is not None and (not isinstance(threads, int) or threads < 1):
            raise RpoError(f"{self.name} sampler: torch_threads must be a positive integer or null")
        ck = merged["checkpoints"]
        if ck is not None and not isinstance(ck, (str, Path, dict)):
            raise RpoError(f"{self.name} sampler: checkpoints must be a folder or a mapping skill -> path")
        super().__init__(**merged)
        self._models: dict[str, tuple[Any, dict[str, Any]]] = {}
        self._surfaces: dict[tuple, Any] = {}

    # ------------------------------------------------------------------------- models

    def run_dir(self, skill: str) -> Path:
        """The checkpoint (run folder or model card) used for ``skill``."""
        ck = self.settings["checkpoints"]
        variant = self.settings["variant"]
        if isinstance(ck, dict):
            if skill in ck:
                path = Path(ck[skill]).expanduser()
                if not path.is_absolute() and not path.exists() and (default_models_dir() / path).exists():
                    return default_models_dir() / path  # relative to the models folder
                return path
            return default_run_dir(variant, skill, default_models_dir())
        return default_run_dir(variant, skill, Path(ck).expanduser() if ck is not None else None)

    def latent_scale(self, skill: str) -> float:
        """The prior's scale for ``skill`` (``latent_scale``: one number, or a mapping
        skill -> number where skills not named get 1)."""
        scales = self.settings["latent_scale"]
        return float(scales.get(skill, 1.0) if isinstance(scales, dict) else scales)

    def _model(self, skill: Skill):
        cached = self._models.get(skill.name)
        if cached is not None:
            return cached
        from rpo_framework.learning.checkpoint import load_checkpoint

        variant = self.settings["variant"]
        path = self.run_dir(skill.name)
        if path.suffix in (".json", ".pt", ".safetensors"):
            card, run = path.with_suffix(".json"), path.parent
        else:
            card, run = path / "best.json", path
        if not card.is_file():
            raise RpoError(
                f"{self.name} sampler: no trained {variant} model for skill {skill.name!r}: {card} does not exist. "
                f"Train one with: rpo train --skill {skill.name} --model {variant} --data <dataset folder from "
                f"'rpo datagen'> --out {run}")
        model, card_data = load_checkpoint(card, expect_variant=variant, expect_skill=skill.name,
                                           expect_arms=list(skill.arms))
        self._models[skill.name] = (model, card_data)
        return model, card_data

    # ----------------------------------------------------------------------- sampling

    def sample(self, cloud: CloudState, skill: Skill, context: SampleContext, n: int) -> list[SkillParams]:
        if n <= 0:
            return []
        import torch

        model, card = self._model(skill)
        rng = context.rng
        n_points = int(card.get("n_points") or len(cloud.points_ds))
        points = np.asarray(cloud.points_ds, float)
        resampled = points.shape != (n_points, 3)
        if resampled:
            points = downsample_uniform(cloud.points, n_points, rng)
        c = points.mean(axis=0)
        x_bar = torch.as_tensor(centered_features(points), dtype=torch.float32)
        generator = torch.Generator().manual_seed(int(rng.integers(0, 2**63 - 1)))
        threads, previous = self.settings["torch_threads"], torch.get_num_threads()
        if threads is not None:
            torch.set_num_threads(threads)
        fixed = context.fixed_subgoal
        m = n * max(1, int(self.settings["fixed_subgoal_oversample"])) if fixed is not None else n
        try:
            scale = self.latent_scale(skill.name)
            latents = m if scale == 1.0 else scale * torch.randn(m, model.latent_channels, generator=generator)
            out = {k: v.numpy().astype(float) for k, v in model.sample(x_bar, latents, generator).items()}
        finally:
            if threads is not None:
                torch.set_num_threads(previous)

        from rpo_framework.learning.data import contact_from_centred, subgoal_from_centred

        if m > n:  # keep the latents whose own subgoal is nearest the fixed one: their contacts suit it
            out = {k: v[_nearest_subgoals(subgoal_from_centred(out["T_o"], c), np.asarray(fixed, float), c, n)]
                   for k, v in out.items()}

        arms = list(card["arms"])
        T_pc_all = out["T_pc"]  # (n, P, A, 7)
        P = T_pc_all.shape[1]
        if self.settings["contact"] == "mean" and P > 1:
            picks = np.full(n, -1)
            chosen = np.empty((n, len(arms), 7))
            for i in range(n):
                for j in range(len(arms)):
                    chosen[i, j, :3] = T_pc_all[i, :, j, :3].mean(axis=0)
                    chosen[i, j, 3:] = _average_quaternion(T_pc_all[i, :, j, 3:])
        else:
            picks = rng.integers(0, P, size=n)
            chosen = T_pc_all[np.arange(n), picks]
        T_pc = contact_from_centred(chosen, c)  # (n, A, 4, 4)
        if self.settings["align_contacts"]:
            T_pc = self._align_contacts(T_pc, cloud)

        surface = context.target_surface
        target = context.surface_points.get(surface)  # the surface's cloud, if it was observed
        mask_prob = out.get("mask")
        crop = settle = None  # the surface cloud around a point and the subgoal settling: once per batch
        results: list[SkillParams] = []
        for i in range(n):
            info: dict[str, Any] = {"sampler": self.name, "variant": self.settings["variant"],
                                    "contact_index": int(picks[i])}
            mask = None
            if context.fixed_subgoal is not None:
                T_o = np.asarray(context.fixed_subgoal, float)
                mask = self._geometric_mask(T_o, points, context, surface)
            elif getattr(skill, "subgoal_space", "SE3") == "SE2":
                cxy = np.array([c[0], c[1], 0.0])
                T_o = _translation(cxy) @ project_se2(from_pose7(out["T_o"][i])) @ _translation(-cxy)
                if mask_prob is not None:
                    mask = mask_prob[i] > self.settings["mask_threshold"]
            elif mask_prob is not None:
                if crop is None:  # every proposal's subgoal, and the planar positions of the centroid
                    preds = subgoal_from_centred(out["T_o"], c)
                    xys = (np.einsum("nij,j->ni", preds[:, :3, :3], c) + preds[:, :3, 3])[:, :2]
                    crop = self._cropper(target, xys)
                    if self.settings["settle_subgoals"]:  # the surface model in the cloud's frame
                        settle = self._settler(cloud, self._surface_height(context, surface, target))
                T_o, mask, reg = self._register_mask(points, c, preds[i], mask_prob[i], context, surface, crop)
                if settle is not None:
                    T_o, reg["settled_deg"] = settle(T_o)
                info.update(reg)
            else:
                T_o = subgoal_from_centred(out["T_o"][i], c)
            if mask_prob is not None:
                info["mask_prob"] = mask_prob[i]
            if resampled:
                info["mask_points"] = points  # the mask indexes these, not cloud.points_ds
            results.append(SkillParams(T_o=T_o, T_pc={a: T_pc[i, j] for j, a in enumerate(arms)}, mask=mask,
                                       target_surface=surface, info=info))
        return results

    def _surface(self, cloud: CloudState):
        """The object's surface model in its root frame (cached per observed object)."""
        key = cloud.root_key()
        surf = self._surfaces.get(key)
        if surf is None:
            surf = object_surface(transform_points(invert(cloud.T_from_root), cloud.points))
            self._surfaces = {key: surf}  # the planner works on one observed object at a time
        return surf

    def _align_contacts(self, T_pc: np.ndarray, cloud: CloudState) -> np.ndarray:
        """Turn each palm of ``T_pc`` (n, A, 4, 4) flat onto the face its normal line meets
        (see the ``align_contacts`` setting)."""
        if cloud.points is None or len(cloud.points) < 10:
            return T_pc
        s = self.settings
        surf = self._surface(cloud)
        T_root = np.asarray(cloud.T_from_root, float)
        flat = T_pc.reshape(-1, 4, 4).copy()
        R_inv = T_root[:3, :3].T
        origin = transform_points(invert(T_root), flat[:, :3, 3])  # root frame
        y = flat[:, :3, 1]
        # the line through each contact along its normal, as contact refinement searches it
        max_d = float(s["align_max_distance"])
        t = np.arange(-_ALIGN_SEARCH, _ALIGN_SEARCH + 1e-9, min(0.002, max_d))
        line = origin[:, None, :] - t[None, :, None] * (y @ R_inv.T)[:, None, :]
        dist, idx = surf.nearest(line.reshape(-1, 3), max_distance=max_d)
        dist, idx = dist.reshape(len(flat), -1), idx.reshape(len(flat), -1)
        best = np.argmin(dist, axis=1)
        rows = np.arange(len(flat))
        found = np.isfinite(dist[rows, best])
        n = np.zeros_like(y)
        n[found] = surf.normals[idx[rows, best][found]] @ T_root[:3, :3].T  # outward normals, node frame
        cos = np.einsum("ij,ij->i", y, n)
        ok = found & (cos >= np.cos(np.radians(float(s["align_max_deg"]))))
        for i in np.flatnonzero(ok):
            flat[i, :3, :3] = rotation_between(y[i], n[i]) @ flat[i, :3, :3]
        return flat.reshape(T_pc.shape)

    # ----------------------------------------------------------------------- subgoals

    @staticmethod
    def _surface_height(context: SampleContext, surface: str | None, target: np.ndarray | None) -> float | None:
        surf = context.surfaces.get(surface) if surface is not None else None
        if surf is not None and hasattr(surf, "top_z"):
            return float(surf.top_z)
        if target is not None and len(target):
            return float(np.median(target[:, 2]))
        return None

    def _geometric_mask(self, T_o, points, context, surface) -> np.ndarray | None:
        top = self._surface_height(context, surface, context.surface_points.get(surface) if surface else None)
        if top is None:
            return None
        return transform_points(T_o, points)[:, 2] - top < MASK_THRESHOLD

    def _cropper(self, target: np.ndarray | None, xys: np.ndarray | None = None):
        """``crop(xy, radius)``: the points of the surface cloud ``target`` within ``radius``
        (at most ``icp_crop_radius``) of ``xy`` (the whole cloud when fewer than 10 are), or ``None``
        without a usable cloud. Given all the ``xys`` (K, 2) it will be asked for, the cloud
        is first cut to their bounding box (one pass over the cloud per batch)."""
        if target is None or len(target) < 10:
            return lambda xy, radius=None: None
        r = float(self.settings["icp_crop_radius"])
        sub = target
        if xys is not None and len(xys):
            lo, hi = np.min(xys, axis=0) - r, np.max(xys, axis=0) + r
            sub = target[np.all((target[:, :2] >= lo) & (target[:, :2] <= hi), axis=1)]

        def crop(xy: np.ndarray, radius: float = r) -> np.ndarray:
            radius = min(radius, r)
            d = sub[:, :2] - xy
            near = sub[np.einsum("ij,ij->i", d, d) < radius * radius]
            return near if len(near) >= 10 else target

        return crop

    def _register_mask(self, points: np.ndarray, c: np.ndarray, pred: np.ndarray, prob: np.ndarray,
                       context: SampleContext, surface: str | None, crop=None):
        """Subgoal from the predicted mask: ICP of the masked points onto the surface cloud
        (``crop(xy)``, from :meth:`_cropper`), keeping the predicted planar position of the
        centroid."""
        s = self.settings
        target = context.surface_points.get(surface) if surface is not None else None
        crop = crop or self._cropper(target)
        top = self._surface_height(context, surface, target)
        if top is None:
            raise RpoError(f"{self.name} sampler: surface {surface!r} has neither a point cloud nor a geometry "
                           f"to register the predicted mask onto")
        mask = prob > s["mask_threshold"]
        if mask.sum() < s["min_mask_points"]:
            mask = np.zeros(len(prob), bool)
            mask[np.argsort(prob)[-int(s["min_mask_points"]):]] = True
        src = points[mask]
        xy = (pred[:3, :3] @ c + pred[:3, 3])[:2]  # predicted planar position of the centroid
        # surface points further than this from the predicted position can never lie within
        # icp_max_distance of a masked point (its distance from the centroid, plus a margin for
        # how far ICP moves it), so they are left out
        reach = float(np.max(np.linalg.norm(src - c, axis=1))) + float(s["icp_max_distance"]) + _ICP_CROP_MARGIN
        local = crop(xy, reach)
        local_o3d = as_registration_target(local) if local is not None else None  # once for every init

        def score(T):  # 10 % of the points under the surface ~ 1 cm between the mask and the surface
            z = points @ T[2, :3] + T[2, 3]  # heights after T
            penetration = float(np.mean(z < top - _PENETRATION_TOL))
            mask_error = float(np.mean(np.abs(z[mask] - top)))
            return penetration + 10.0 * mask_error, penetration, mask_error

        accept = float(s["icp_accept"])
        starts = []
        for name in s["icp_inits"]:
            R0 = self._initial_rotation(name, pred, src, c)
            moved = (src - c) @ R0.T
            T0 = _translation([xy[0], xy[1], top - moved[:, 2].mean()]) @ make_transform(R0) @ _translation(-c)
            starts.append((score(T0)[0] if accept > 0 else 0.0, name, T0))
        starts.sort(key=lambda st: st[0])  # the most promising start first (stable: in order at 0)
        best = None
        for _, name, T0 in starts:
            if local is not None:
                reg = icp(src, local_o3d, init=T0, max_correspondence_distance=s["icp_max_distance"])
                T, fitness, rmse = reg.transform, reg.fitness, reg.inlier_rmse
            else:
                T, fitness, rmse = T0, float("nan"), float("nan")
            T = T.copy()
            new_c = T[:3, :3] @ c + T[:3, 3]
            T[:2, 3] += xy - new_c[:2]  # keep the predicted planar translation
            sc, penetration, mask_error = score(T)
            if best is None or sc < best[0]:
                best = (sc, T, {"icp_init": name, "icp_fitness": fitness, "icp_rmse": rmse,
                                "penetration": penetration, "mask_error": mask_error})
            if best[0] <= accept:
                break
        return best[1], mask, best[2]

    def _settler(self, cloud: CloudState, top: float | None):
        """``settle(T) -> (T', degrees)``: ``T`` turned, by the smallest rotation about the
        moved centroid, so that the face of the object's surface model
        (:func:`~rpo_framework.geometry.object_surface`) it puts most nearly face-down lies flat
        on the surface at height ``top``, when that takes at most ``settle_max_deg``, and the
        angle turned (``T`` and 0 otherwise)."""
        if top is None or cloud.points is None or len(cloud.points) < 10:
            return lambda T: (T, 0.0)
        surf = self._surface(cloud)
        if not surf.planes:
            return lambda T: (T, 0.0)
        T_root = np.asarray(cloud.T_from_root, float)  # everything in the cloud's frame from here
        normals = np.array([pl.normal for pl in surf.planes]) @ T_root[:3, :3].T
        centroids = transform_points(T_root, np.array([pl.centroid for pl in surf.planes]))  # the inliers' means
        c = transform_points(T_root, surf.points.mean(axis=0))
        cos_max = np.cos(np.radians(float(self.settings["settle_max_deg"])))
        down = np.array([0.0, 0.0, -1.0])

        def settle(T: np.ndarray) -> tuple[np.ndarray, float]:
            n = normals @ T[:3, :3].T
            k = int(np.argmin(n[:, 2]))  # the face turned most nearly down
            if -n[k, 2] < cos_max:
                return T, 0.0
            moved_c = T[:3, :3] @ c + T[:3, 3]
            T = _translation(moved_c) @ make_transform(rotation_between(n[k], down)) @ _translation(-moved_c) @ T
            T = _translation([0.0, 0.0, top - float(T[2, :3] @ centroids[k] + T[2, 3])]) @ T
            return T, float(np.degrees(np.arccos(np.clip(-n[k, 2], -1.0, 1.0))))

        return settle

    @staticmethod
    def _initial_rotation(name: str, pred: np.ndarray, src: np.ndarray, c: np.ndarray) -> np.ndarray:
        if name == "pitch":
            return _PITCH
        if name == "predicted":
            return pred[:3, :3]
        # mask_normal: turn the masked points' plane normal (pointing out of the object) down
        centre = src.mean(axis=0)
        normal = np.linalg.svd(src - centre, full_matrices=False)[2][-1]
        if normal @ (centre - c) < 0:
            normal = -normal
        return rotation_between(normal / np.linalg.norm(normal), np.array([0.0, 0.0, -1.0]))


class GATCVAESampler(_CVAESampler):
    """The paper's GAT CVAE sampler (``joint_mask`` by default; ``indep_mask``, ``joint_trans``)."""

    name = "gat_cvae"
    variants = ("joint_mask", "indep_mask", "joint_trans")


class PointNetCVAESampler(_CVAESampler):
    """The PointNet++ CVAE sampler (joint model with mask; ``variant`` is ``pointnet``)."""

    name = "pointnet_cvae"
    variants = ("pointnet",)


@hookimpl
def rpo_register_samplers():
    return [GATCVAESampler, PointNetCVAESampler]
