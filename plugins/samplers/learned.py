"""The learned samplers ``gat_cvae`` and ``pointnet_cvae``: the paper's CVAE skill samplers
(:mod:`rpo_framework.learning.models`), one trained model per skill.

A call ``sample(cloud, skill, context, n)`` runs in named steps:

1. :meth:`~_CVAESampler._points` -- the cloud's ``points_ds`` (re-drawn from ``points`` when
   its size differs from the model's);
2. :meth:`~_CVAESampler._decode` -- ``n`` latents ``z ~ N(0, s^2 I)`` (``latent_scale``; a
   torch generator seeded from ``context.rng``) decoded in one batched forward pass; on the
   final step (``context.fixed_subgoal``) ``fixed_subgoal_oversample`` times as many, for
   two-palm skills ``antipodal_oversample`` times as many;
3. :meth:`~_CVAESampler._contacts` -- one of the per-point contact predictions at random
   (``contact: mean`` averages them) in the world frame, each palm turned flat onto the face
   its normal meets (``align_contacts``; the object's faces, with the unseen one it rests
   on, ``support_face``); on the final step :meth:`~_CVAESampler._suited` orders them:
   first those whose palms, turned in-plane, clear the surfaces at the start and after the
   fixed subgoal (``fixed_subgoal_clear_palms``), then those whose own subgoal is nearest
   it; two-palm proposals that do not squeeze antipodally are dropped
   (:meth:`~_CVAESampler._antipodal`), and ``n`` at most are kept;
4. :meth:`~_CVAESampler._subgoals` -- the fixed subgoal on the final step; for pull / push
   (SE(2)) the predicted motion projected to SE(2); for grasp-reorient / pick-place with a
   mask model the thresholded mask registered with ICP onto the target surface's cloud
   from each start of ``icp_inits`` (keeping the predicted planar translation), then
   settled flat (``settle_subgoals``); ``joint_trans`` models' predicted transform as it is.

Settings: :class:`CVAESettings` (``variant``: :class:`GATCVAESettings`,
:class:`PointNetCVAESettings`), each setting with its default and meaning; what each does
and the measurements behind the defaults are in ``docs/learning.md`` ("The samplers").
Torch is imported on first use, so registering the plugin costs nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, StrictBool, StrictInt, field_validator

from rpo_framework import hookimpl
from rpo_framework.cloud_cache import RootCache
from rpo_framework.datagen.format import MASK_THRESHOLD
from rpo_framework.errors import RpoError
from rpo_framework.geometry import (as_registration_target, centered_features, downsample_uniform, from_pose7, icp, invert,
                                    make_transform, object_surface, project_se2, rotation_about, rotation_between,
                                    transform_points, with_support_face)
from rpo_framework.interfaces import CloudState, SampleContext, Sampler, Skill, SkillParams
from rpo_framework.learning import default_models_dir, default_run_dir
from rpo_framework.robot import palms_clear
from rpo_framework.settings import PluginSettings

_ICP_INITS = ("pitch", "predicted", "mask_normal")


class CVAESettings(PluginSettings):
    """The learned samplers' settings (``samplers.settings.gat_cvae`` in a task)."""

    variant: str = Field("joint_mask", description="which trained model to load")
    checkpoints: str | Path | dict[str, str | Path] | None = Field(None, description=(
        "where the trained models are: a models folder with run folders <variant>/<skill>/ (default "
        "$RPO_MODELS_DIR, else models/ at the source checkout's root), or a mapping {skill: run folder or model "
        "card}; a relative path that does not exist from the working directory is looked up in the models folder"))
    mask_threshold: float = Field(0.5, gt=0.0, lt=1.0, description="probability above which a point is in the mask")
    min_mask_points: int = Field(6, ge=3, description="fewer masked points than this: use the most probable ones")
    contact: Literal["random", "mean"] = Field(
        "random", description="a random one of the per-point contact predictions, or their mean")
    icp_inits: list[Literal["pitch", "predicted", "mask_normal"]] = Field(
        list(_ICP_INITS), min_length=1, description="initial rotations ICP starts from")
    icp_max_distance: float = Field(0.02, description="m, ICP correspondence distance")
    icp_crop_radius: float = Field(0.15, description="m, surface points used around the predicted position")
    icp_accept: float = Field(0.0, ge=0.0, description=(
        "keep the first registration (starts tried best-first) whose score is at most this; 0: register every "
        "start and keep the best"))
    settle_subgoals: StrictBool = Field(True, description=(
        "turn each registered subgoal so that the face it puts most nearly down lies flat on the surface"))
    settle_max_deg: float = Field(15.0, gt=0.0, le=90.0, description="largest such turn, deg")
    support_face: StrictBool = Field(True, description=(
        "add the face the observed object rests on (no camera sees it) to the surface model that settling and "
        "contact alignment use"))
    torch_threads: StrictInt | None = Field(
        1, ge=1, description="intra-op threads of the forward pass (restored after); null keeps torch's setting")
    latent_scale: float | dict[str, float] = Field(1.0, description=(
        "latents drawn from N(0, s^2 I): 1 is the paper's prior; one number, or a mapping {skill: s} (skills not "
        "named get 1)"))
    fixed_subgoal_oversample: StrictInt = Field(8, ge=1, description=(
        "on a step with a fixed subgoal, decode this many times n latents and keep the n whose own subgoal is "
        "nearest it"))
    fixed_subgoal_clear_palms: StrictBool = Field(True, description=(
        "on a step with a fixed subgoal, turn each palm about its normal to the nearest of palm_angles in-plane "
        "angles at which it clears the surfaces at the start and after that subgoal, and keep first the decoded "
        "proposals whose palms all clear"))
    clear_palms: StrictBool = Field(False, description=(
        "on a lifting step (SE(3) subgoal) without a fixed subgoal, turn each palm about its normal to the nearest "
        "of palm_angles in-plane angles at which it clears the surfaces at the start and after the proposal's own "
        "subgoal"))
    antipodal_normal_deg: float = Field(15.0, gt=0.0, le=180.0, description=(
        "two-palm skills: keep only proposals whose palm normals (after alignment) are within this of opposite, as "
        "every squeeze in the data is; 180 with antipodal_line_deg 180: no such filter"))
    antipodal_line_deg: float = Field(30.0, gt=0.0, le=180.0, description=(
        "two-palm skills: and whose line between the palm centres is within this of both normals"))
    antipodal_oversample: StrictInt = Field(3, ge=1, description=(
        "two-palm skills, with that filter: decode this many times n latents to keep n"))
    palm_angles: StrictInt = Field(24, ge=1, description="in-plane palm angles (the full circle) tried for that")
    palm_clearance: float = Field(0.005, ge=0.0, description="m, lowest palm corner above the surface for that")
    align_contacts: StrictBool = Field(
        True, description="turn each palm flat onto the face its normal line meets")
    align_max_deg: float = Field(45.0, gt=0.0, le=180.0, description="largest such turn, deg")
    align_max_distance: float = Field(
        0.01, gt=0.0, description="m, the face point must lie this close to the palm's normal line")
    level_deg: float = Field(3.0, ge=0.0, lt=90.0, description=(
        "deg: an aligned palm whose normal is within this of vertical is turned to exactly vertical (every "
        "support is horizontal, so a face within the cloud's tilt error of level is taken as parallel to it); "
        "0: off"))
    plumb: StrictBool = Field(False, description=(
        "with level_deg: a palm whose normal is within level_deg of horizontal is turned to exactly horizontal"))

    @field_validator("checkpoints", mode="before")
    @classmethod
    def _folder_or_mapping(cls, v: Any) -> Any:
        if v is not None and not isinstance(v, (str, Path, dict)):
            raise ValueError("must be a folder or a mapping skill -> path")
        return v

    @field_validator("latent_scale", mode="before")
    @classmethod
    def _scale(cls, v: Any) -> Any:
        for scale in (v.values() if isinstance(v, dict) else [v]):
            if not 0.0 < _as_float(scale) <= 10.0:
                raise ValueError(f"must be a number in (0, 10] or a mapping skill -> such a number, got {v!r}")
        return v


class GATCVAESettings(CVAESettings):
    variant: Literal["joint_mask", "indep_mask", "joint_trans"] = Field(
        "joint_mask", description="which trained model to load")


class PointNetCVAESettings(CVAESettings):
    variant: Literal["pointnet"] = Field("pointnet", description="which trained model to load (the only one)")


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
    Settings = CVAESettings

    def __init__(self, **settings: Any):
        super().__init__(**settings)
        self._models: dict[str, tuple[Any, dict[str, Any]]] = {}
        self._surfaces: RootCache[Any] = RootCache(1)  # the planner works on one observed object at a time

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
        model, card = self._model(skill)
        arms = list(card["arms"])
        points, resampled = self._points(cloud, card, context.rng)
        c = points.mean(axis=0)
        squeeze = len(arms) == 2 and self._antipodal_limits() is not None
        factor = int(self.settings["antipodal_oversample"]) if squeeze else 1
        if context.fixed_subgoal is not None:
            factor *= int(self.settings["fixed_subgoal_oversample"])
        out = self._decode(model, points, c, skill, context, n * factor)
        picks, T_pc = self._contacts(out["T_pc"], c, cloud, context.rng)
        if factor > 1 or squeeze:  # keep the n proposals that suit best
            order = np.arange(len(T_pc))
            if context.fixed_subgoal is not None:
                order = self._suited(out, T_pc, c, cloud, context)
            if squeeze:
                order = order[self._antipodal(T_pc)[order]]
            keep = order[:n]
            out, picks, T_pc = {k: v[keep] for k, v in out.items()}, picks[keep], T_pc[keep]
        surface = context.target_surface
        subgoals = self._subgoals(out, points, c, cloud, skill, context, surface)
        if (self.settings["clear_palms"] and context.fixed_subgoal is None
                and getattr(skill, "subgoal_space", "SE3") == "SE3"):
            start_z, goal_z = self._support_heights(cloud, context)
            if start_z is not None and goal_z is not None:
                for i, (T_o, _, _) in enumerate(subgoals):  # T_pc[i:i + 1] is a view: turned in place
                    self._clear_palms(T_pc[i:i + 1], np.asarray(T_o, float), start_z, goal_z)
        mask_prob = out.get("mask")
        results: list[SkillParams] = []
        for i, (T_o, mask, extra) in enumerate(subgoals):
            info: dict[str, Any] = {"sampler": self.name, "variant": self.settings["variant"],
                                    "contact_index": int(picks[i]), **extra}
            if mask_prob is not None:
                info["mask_prob"] = mask_prob[i]
            if resampled:
                info["mask_points"] = points  # the mask indexes these, not cloud.points_ds
            results.append(SkillParams(T_o=T_o, T_pc={a: T_pc[i, j] for j, a in enumerate(arms)}, mask=mask,
                                       target_surface=surface, info=info))
        return results

    # ------------------------------------------------------------------ sampling steps

    @staticmethod
    def _points(cloud: CloudState, card: dict[str, Any], rng: np.random.Generator) -> tuple[np.ndarray, bool]:
        """The model's input cloud: ``cloud.points_ds``, or ``points`` re-drawn to the
        model's size when that differs (then ``True``)."""
        n_points = int(card.get("n_points") or len(cloud.points_ds))
        points = np.asarray(cloud.points_ds, float)
        resampled = points.shape != (n_points, 3)
        if resampled:
            points = downsample_uniform(cloud.points, n_points, rng)
        return points, resampled

    def _decode(self, model: Any, points: np.ndarray, c: np.ndarray, skill: Skill, context: SampleContext,
                m: int) -> dict[str, np.ndarray]:
        """``m`` proposals of the network in one forward pass, centred at ``c``: ``T_o``,
        ``T_pc`` (m, P, A, 7) and, for mask models, ``mask``."""
        import torch

        x_bar = torch.as_tensor(centered_features(points), dtype=torch.float32)
        generator = torch.Generator().manual_seed(int(context.rng.integers(0, 2**63 - 1)))
        threads, previous = self.settings["torch_threads"], torch.get_num_threads()
        if threads is not None:
            torch.set_num_threads(threads)
        try:
            scale = self.latent_scale(skill.name)
            latents = m if scale == 1.0 else scale * torch.randn(m, model.latent_channels, generator=generator)
            out = {k: v.numpy().astype(float) for k, v in model.sample(x_bar, latents, generator).items()}
        finally:
            if threads is not None:
                torch.set_num_threads(previous)
        return out

    def _suited(self, out: dict[str, np.ndarray], T_pc: np.ndarray, c: np.ndarray, cloud: CloudState,
                context: SampleContext) -> np.ndarray:
        """The decoded proposals of a fixed-subgoal step, best first: those whose own subgoal
        is nearest the fixed one (the joint models tie contacts to the subgoal), with
        ``fixed_subgoal_clear_palms`` first those whose palms (turned in-plane in place,
        :meth:`_clear_palms`) clear the surfaces at the start and the goal."""
        from rpo_framework.learning.data import subgoal_from_centred

        fixed = np.asarray(context.fixed_subgoal, float)
        order = _nearest_subgoals(subgoal_from_centred(out["T_o"], c), fixed, c, len(T_pc))
        if self.settings["fixed_subgoal_clear_palms"]:
            start_z, goal_z = self._support_heights(cloud, context)
            if start_z is not None and goal_z is not None:
                clear = self._clear_palms(T_pc, fixed, start_z, goal_z)
                order = order[np.argsort(~clear[order], kind="stable")]
        return order

    def _antipodal_limits(self) -> tuple[float, float] | None:
        normal, line = float(self.settings["antipodal_normal_deg"]), float(self.settings["antipodal_line_deg"])
        return None if normal >= 180.0 and line >= 180.0 else (normal, line)

    def _antipodal(self, T_pc: np.ndarray) -> np.ndarray:
        """(m,) whether the two palms of each proposal (``T_pc`` (m, 2, 4, 4)) squeeze
        antipodally: normals within ``antipodal_normal_deg`` of opposite, the line between
        the palm centres within ``antipodal_line_deg`` of both normals."""
        normal, line = self._antipodal_limits() or (180.0, 180.0)
        n_a, n_b = T_pc[:, 0, :3, 1], T_pc[:, 1, :3, 1]
        d = T_pc[:, 0, :3, 3] - T_pc[:, 1, :3, 3]
        d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)

        def deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
            return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", u, v), -1.0, 1.0)))

        return (deg(n_a, -n_b) <= normal) & (np.maximum(deg(d, n_a), deg(d, -n_b)) <= line)

    def _clear_palms(self, T_pc: np.ndarray, T_fixed: np.ndarray, start_z: float, goal_z: float) -> np.ndarray:
        """Turn each palm of ``T_pc`` (m, A, 4, 4, changed in place) about its normal by the
        smallest of ``palm_angles`` steps at which its lowest corner stays ``palm_clearance``
        above ``start_z`` now and ``goal_z`` after ``T_fixed`` (the heuristic's test,
        :func:`~rpo_framework.robot.palms_clear`); returns (m,) whether every palm clears."""
        k = int(self.settings["palm_angles"])
        steps = np.arange(k)
        angles = 2 * np.pi / k * np.where(steps <= k // 2, steps, steps - k)  # 0, +1, ..., -1 steps
        angles = angles[np.argsort(np.abs(angles), kind="stable")]
        gap = float(self.settings["palm_clearance"])
        clear = np.ones(len(T_pc), bool)
        for i in range(len(T_pc)):
            for j in range(T_pc.shape[1]):
                T = T_pc[i, j]
                x, y, z = T[:3, 0], T[:3, 1], T[:3, 2]
                fronts = np.cos(angles)[:, None] * z + np.sin(angles)[:, None] * x
                ok = np.flatnonzero(palms_clear(T[:3, 3], y, fronts, T_fixed, start_z + gap, goal_z + gap))
                if not ok.size:
                    clear[i] = False
                elif ok[0]:
                    T[:3, :3] = rotation_about(y, angles[ok[0]]) @ T[:3, :3]
        return clear

    def _contacts(self, T_pc_all: np.ndarray, c: np.ndarray, cloud: CloudState,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Each proposal's palm poses (n, A, 4, 4) in the world frame from the per-point
        predictions ``T_pc_all`` (n, P, A, 7): a random point's (its index in ``picks``)
        or, with ``contact: mean``, their average (index -1); aligned to the cloud's faces
        with ``align_contacts``."""
        from rpo_framework.learning.data import contact_from_centred

        n, P, n_arms = T_pc_all.shape[:3]
        if self.settings["contact"] == "mean" and P > 1:
            picks = np.full(n, -1)
            chosen = np.empty((n, n_arms, 7))
            for i in range(n):
                for j in range(n_arms):
                    chosen[i, j, :3] = T_pc_all[i, :, j, :3].mean(axis=0)
                    chosen[i, j, 3:] = _average_quaternion(T_pc_all[i, :, j, 3:])
        else:
            picks = rng.integers(0, P, size=n)
            chosen = T_pc_all[np.arange(n), picks]
        T_pc = contact_from_centred(chosen, c)  # (n, A, 4, 4)
        if self.settings["align_contacts"]:
            T_pc = self._align_contacts(T_pc, cloud)
        if self.settings["level_deg"] > 0:
            T_pc = self._level_contacts(T_pc)
        return picks, T_pc

    def _subgoals(self, out: dict[str, np.ndarray], points: np.ndarray, c: np.ndarray, cloud: CloudState,
                  skill: Skill, context: SampleContext, surface: str) -> list[tuple[np.ndarray, Any, dict]]:
        """``(T_o, mask, info)`` of every proposal: the fixed subgoal (with its geometric
        mask), an SE(2) projection for planar skills, a mask registered onto ``surface``
        (:meth:`_registered_subgoals`), or the predicted transform as it is."""
        from rpo_framework.learning.data import subgoal_from_centred

        n, mask_prob = len(out["T_pc"]), out.get("mask")
        if context.fixed_subgoal is not None:
            return [(T_o, self._geometric_mask(T_o, points, context, surface), {})
                    for T_o in (np.asarray(context.fixed_subgoal, float) for _ in range(n))]
        if getattr(skill, "subgoal_space", "SE3") == "SE2":
            cxy = np.array([c[0], c[1], 0.0])
            return [(_translation(cxy) @ project_se2(from_pose7(out["T_o"][i])) @ _translation(-cxy),
                     None if mask_prob is None else mask_prob[i] > self.settings["mask_threshold"], {})
                    for i in range(n)]
        if mask_prob is not None:
            return self._registered_subgoals(out, points, c, cloud, context, surface)
        return [(subgoal_from_centred(out["T_o"][i], c), None, {}) for i in range(n)]

    def _registered_subgoals(self, out: dict[str, np.ndarray], points: np.ndarray, c: np.ndarray,
                             cloud: CloudState, context: SampleContext,
                             surface: str) -> list[tuple[np.ndarray, np.ndarray, dict]]:
        """SE(3) subgoals from the predicted masks: each registered with ICP onto the
        surface's cloud around its predicted position (:meth:`_register_mask`) and settled
        flat (``settle_subgoals``, :meth:`_settler`)."""
        from rpo_framework.learning.data import subgoal_from_centred

        target = context.surface_points.get(surface)  # the surface's cloud, if it was observed
        preds = subgoal_from_centred(out["T_o"], c)
        xys = (np.einsum("nij,j->ni", preds[:, :3, :3], c) + preds[:, :3, 3])[:, :2]  # predicted centroid positions
        crop = self._cropper(target, xys)  # the surface cloud around a point: once per batch
        settle = None
        if self.settings["settle_subgoals"]:  # the surface model in the cloud's frame
            settle = self._settler(cloud, self._surface_height(context, surface, target))
        results = []
        for i in range(len(preds)):
            T_o, mask, reg = self._register_mask(points, c, preds[i], out["mask"][i], context, surface, crop)
            if settle is not None:
                T_o, reg["settled_deg"] = settle(T_o)
            results.append((T_o, mask, reg))
        return results

    def _surface(self, cloud: CloudState):
        """The object's surface model in its root frame (cached per observed object), with
        the face it rests on (``support_face``)."""
        if self.settings["support_face"]:
            return self._surfaces.get(cloud, lambda P: with_support_face(object_surface(P)))
        return self._surfaces.get(cloud, object_surface)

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
        # only points of a face (an edge point's normal is no face to lie flat on) whose normal is within
        # align_max_deg of the palm's: the nearest such point along the line gives the face
        normals = np.vstack([surf.normals, np.zeros(3)]) @ T_root[:3, :3].T  # outward, node frame; last: none
        on_face = np.append(surf.on_face, False)
        cos = np.einsum("lij,lj->li", normals[idx], y)
        dist[~on_face[idx] | (cos < np.cos(np.radians(float(s["align_max_deg"]))))] = np.inf
        best = np.argmin(dist, axis=1)
        rows = np.arange(len(flat))
        ok = np.isfinite(dist[rows, best])
        n = normals[idx[rows, best]]
        for i in np.flatnonzero(ok):
            flat[i, :3, :3] = rotation_between(y[i], n[i]) @ flat[i, :3, :3]
        return flat.reshape(T_pc.shape)

    def _level_contacts(self, T_pc: np.ndarray) -> np.ndarray:
        """Turn each palm of ``T_pc`` (n, A, 4, 4) whose normal is within ``level_deg`` of
        vertical to exactly vertical, about its contact point (see that setting)."""
        flat = T_pc.reshape(-1, 4, 4).copy()
        up = flat[:, 2, 1]  # the palm normal's z (world): +-1 on a horizontal face, 0 on a vertical one
        lim = np.radians(float(self.settings["level_deg"]))
        for i in range(len(flat)):
            y = flat[i, :3, 1]
            if abs(up[i]) >= np.cos(lim):
                target = np.array([0.0, 0.0, np.sign(up[i])])
            elif self.settings["plumb"] and abs(up[i]) <= np.sin(lim):
                target = np.array([y[0], y[1], 0.0]) / np.linalg.norm(y[:2])
            else:
                continue
            flat[i, :3, :3] = rotation_between(y, target) @ flat[i, :3, :3]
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

    def _support_heights(self, cloud: CloudState, context: SampleContext) -> tuple[float | None, float | None]:
        """Top heights of the surface the object rests on now and of the step's target
        surface (``None`` where unknown): the heights palms must clear at start and goal."""
        target = context.target_surface
        return (self._surface_height(context, cloud.surface or target, None),
                self._surface_height(context, target, context.surface_points.get(target)))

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
    Settings = GATCVAESettings


class PointNetCVAESampler(_CVAESampler):
    """The PointNet++ CVAE sampler (joint model with mask; ``variant`` is ``pointnet``)."""

    name = "pointnet_cvae"
    variants = ("pointnet",)
    Settings = PointNetCVAESettings


@hookimpl
def rpo_register_samplers():
    return [GATCVAESampler, PointNetCVAESampler]
