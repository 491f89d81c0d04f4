r"""Training data for the learned samplers: a torch dataset over a dataset folder.

A dataset folder is the output of ``rpo datagen`` in the format of
:mod:`rpo_framework.datagen.format` (``manifest.json`` and ``.npz`` shards). For each
sample the network sees :math:`\bar{X}` of the downsampled cloud ``points_ds`` and
learns the targets as 7-vectors ``(x, y, z, qx, qy, qz, qw)`` in the *centred frame* of
that cloud, with centroid :math:`c`:

* contact pose :math:`T^{p_c}`: position :math:`p - c`, the tip frame's rotation;
* subgoal :math:`T^o` (a world-frame transform, :math:`X' = T^o X`): the same motion
  about the centroid, :math:`\bar{T}^o = \mathrm{Tr}(-c)\, T^o\, \mathrm{Tr}(c)`, whose
  translation :math:`R c + t - c` is the centroid's displacement and does not depend on
  where the object stands.

:func:`subgoal_from_centred` and :func:`contact_from_centred` map predictions back to the
world frame; the samplers use them.

**Mirror symmetry.** The robot and table are symmetric under the reflection
:math:`y \rightarrow -y` (:data:`REFLECTION`), so data of a right-arm skill serve its
left-arm mirror (``pull_right`` -> ``pull_left``) and bimanual data can be mirrored with
the arms swapped. Points map to :math:`M p`, subgoals to :math:`M T^o M` (a proper rigid
transform). A tip frame is right-handed with the gel pad normal :math:`-y` and the palm's
front :math:`z` on both palms, so the mirrored palm keeps the mirrored :math:`y` and
:math:`z` axes and flips :math:`x`: :math:`R' = M R\, \mathrm{diag}(-1, 1, 1)`,
:math:`p' = M p`. The pad still presses into the (mirrored) object and the palm's front
keeps pointing the same way relative to the table.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from torch.utils.data import Dataset, Subset

from ..datagen.format import Sample, read_manifest, read_shard, sha256_of
from ..errors import RpoError
from ..geometry import centered_features
from ..interfaces import ARMS
from . import mirror_skill

#: The mirror :math:`y \rightarrow -y` of the world frame (4x4).
REFLECTION = np.diag([1.0, -1.0, 1.0, 1.0])
_TIP_FLIP = np.diag([-1.0, 1.0, 1.0, 1.0])


# ------------------------------------------------------------------------ pose conversion


def _matrix_to_pose7(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) -> (..., 7) with unit quaternions, canonical sign qw >= 0."""
    T = np.asarray(T, float)
    shape = T.shape[:-2]
    flat = T.reshape(-1, 4, 4)
    q = Rotation.from_matrix(flat[:, :3, :3]).as_quat() if len(flat) else np.zeros((0, 4))
    q[q[:, 3] < 0] *= -1
    return np.concatenate([flat[:, :3, 3], q], axis=-1).reshape(*shape, 7)


def _pose7_to_matrix(v: np.ndarray) -> np.ndarray:
    """(..., 7) -> (..., 4, 4); quaternions are normalised."""
    v = np.asarray(v, float)
    shape = v.shape[:-1]
    flat = v.reshape(-1, 7)
    T = np.tile(np.eye(4), (len(flat), 1, 1))
    if len(flat):
        T[:, :3, :3] = Rotation.from_quat(flat[:, 3:]).as_matrix()
        T[:, :3, 3] = flat[:, :3]
    return T.reshape(*shape, 4, 4)


def _translation(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, float)
    T = np.broadcast_to(np.eye(4), (*c.shape[:-1], 4, 4)).copy()
    T[..., :3, 3] = c
    return T


def subgoal_to_centred(T_o: np.ndarray, centroid: np.ndarray) -> np.ndarray:
    r"""World subgoals :math:`(\ldots, 4, 4)` and cloud centroids :math:`(\ldots, 3)` ->
    centred-frame 7-vectors :math:`(\ldots, 7)`."""
    c = np.asarray(centroid, float)
    return _matrix_to_pose7(_translation(-c) @ np.asarray(T_o, float) @ _translation(c))


def subgoal_from_centred(pose7: np.ndarray, centroid: np.ndarray) -> np.ndarray:
    r"""Inverse of :func:`subgoal_to_centred`: :math:`(\ldots, 7)` -> world
    :math:`(\ldots, 4, 4)`."""
    c = np.asarray(centroid, float)
    return _translation(c) @ _pose7_to_matrix(pose7) @ _translation(-c)


def contact_to_centred(T_pc: np.ndarray, centroid: np.ndarray) -> np.ndarray:
    r"""World tip poses :math:`(\ldots, 4, 4)` -> 7-vectors :math:`(\ldots, 7)` with the
    position relative to the centroid (broadcast against :math:`(\ldots, 3)`)."""
    v = _matrix_to_pose7(T_pc)
    v[..., :3] -= np.asarray(centroid, float)
    return v


def contact_from_centred(pose7: np.ndarray, centroid: np.ndarray) -> np.ndarray:
    r"""Inverse of :func:`contact_to_centred`: :math:`(\ldots, 7)` -> world
    :math:`(\ldots, 4, 4)`."""
    v = np.array(pose7, float)
    v[..., :3] += np.asarray(centroid, float)
    return _pose7_to_matrix(v)


# ----------------------------------------------------------------------------- reflection


def mirror_arm(arm: str) -> str:
    """``"left"`` <-> ``"right"``."""
    if arm not in ARMS:
        raise ValueError(f"unknown arm {arm!r}")
    return "right" if arm == "left" else "left"


def reflect_points(P: np.ndarray) -> np.ndarray:
    """Points :math:`(\\ldots, 3)` mirrored by :math:`y \\rightarrow -y`."""
    P = np.array(P, copy=True)
    P[..., 1] *= -1
    return P


def reflect_subgoal(T_o: np.ndarray) -> np.ndarray:
    """A world-frame object transform :math:`(\\ldots, 4, 4)` mirrored: :math:`M T M`."""
    return REFLECTION @ np.asarray(T_o, float) @ REFLECTION


def reflect_contact(T_pc: np.ndarray) -> np.ndarray:
    """A tip-frame pose :math:`(\\ldots, 4, 4)` mirrored into the other palm's frame:
    position :math:`M p`, rotation :math:`M R\\, \\mathrm{diag}(-1, 1, 1)` (see the module
    docstring)."""
    return REFLECTION @ np.asarray(T_pc, float) @ _TIP_FLIP


def reflect_sample(sample: Sample) -> Sample:
    """A :class:`~rpo_framework.datagen.format.Sample` mirrored by :math:`y \\rightarrow -y`:
    clouds, subgoals and surface mirrored, each contact moved to the mirrored arm
    (``T_pc["right"]`` becomes ``T_pc["left"]``); the mask is unchanged (the mirror of a
    point that ends on the surface ends on the mirrored surface). Applying it twice gives
    the sample back."""
    return replace(
        sample,
        points=reflect_points(sample.points),
        points_ds=reflect_points(sample.points_ds),
        T_o=reflect_subgoal(sample.T_o),
        T_o_requested=reflect_subgoal(sample.T_o_requested),
        T_pc={mirror_arm(a): reflect_contact(T) for a, T in sample.T_pc.items()},
        mask=np.array(sample.mask, copy=True),
        surface_points=reflect_points(sample.surface_points),
        info={**sample.info, "reflected": not sample.info.get("reflected", False)},
    )


# -------------------------------------------------------------------------------- dataset


#: Object ids of the ``i``-th folder of a multi-folder :class:`SkillDataset` are offset by
#: ``i * OBJECT_ID_STRIDE`` (folders made with the same seed reuse ids for other cuboids).
OBJECT_ID_STRIDE = 10**12


def _load_view(path: Path) -> dict[str, Any]:
    """The arrays and metadata of one training view (:mod:`~rpo_framework.datagen.view`)."""
    from ..datagen.view import read_view

    a, meta = read_view(path)
    manifest = meta["manifest"]
    arms = list(manifest.get("arms") or [])
    if not arms or any(x not in ARMS for x in arms):
        raise RpoError(f"{path}: the view's manifest has no valid 'arms' (got {arms!r})")
    if len(a["seed"]) == 0:
        raise RpoError(f"{path}: the dataset has no samples")
    return {"root": path, "manifest": manifest, "arms": arms, "skill": str(manifest.get("skill", "")),
            "sha256": meta["manifest_sha256"], "points": a["points_ds"].astype(np.float64), "T_o": a["T_o"],
            "T_pc": a["T_pc"], "mask": a["mask"].astype(bool), "object_id": a["object_id"].astype(np.int64)}


def _load_folder(root: Path, verify: bool) -> dict[str, Any]:
    """The arrays and metadata of one dataset folder, or of a training view."""
    from ..datagen.view import is_view

    if is_view(root):
        return _load_view(root)
    manifest = read_manifest(root)
    source_arms = list(manifest.get("arms") or [])
    if not source_arms or any(a not in ARMS for a in source_arms):
        raise RpoError(f"{root}: manifest has no valid 'arms' (got {source_arms!r})")
    points, T_o, T_pc, mask, obj = [], [], [], [], []
    files = [entry["file"] for entry in manifest.get("shards", [])]
    twice = sorted({f for f in files if files.count(f) > 1})
    if twice:
        raise RpoError(f"{root}: manifest.json lists shard{'s' if len(twice) > 1 else ''} {', '.join(twice)} more than once")
    for entry in manifest.get("shards", []):
        path = root / entry["file"]
        if not path.is_file():
            raise RpoError(f"{root}: shard {entry['file']} listed in manifest.json is missing")
        if verify and entry.get("sha256") and sha256_of(path) != entry["sha256"]:
            raise RpoError(f"{path}: sha256 does not match manifest.json (corrupt or replaced shard)")
        a, meta = read_shard(path)
        if list(meta.get("arms", source_arms)) != source_arms:
            raise RpoError(f"{path}: arms {meta.get('arms')} differ from the manifest's {source_arms}")
        if "samples" in entry and int(entry["samples"]) != len(a["seed"]):
            raise RpoError(f"{path}: holds {len(a['seed'])} samples, manifest.json says {entry['samples']}")
        if len(a["seed"]) == 0:
            continue
        points.append(a["points_ds"].astype(np.float64))
        T_o.append(a["T_o"])
        T_pc.append(a["T_pc"])
        mask.append(a["mask"])
        obj.append(a["object_id"])
    if not points:
        raise RpoError(f"{root}: the dataset has no samples")
    n_points = {p.shape[1] for p in points}
    if len(n_points) != 1:
        raise RpoError(f"{root}: shards have different cloud sizes {sorted(n_points)}")
    return {"root": root, "manifest": manifest, "arms": source_arms, "skill": str(manifest.get("skill", "")),
            "sha256": hashlib.sha256((root / "manifest.json").read_bytes()).hexdigest(),
            "points": np.concatenate(points), "T_o": np.concatenate(T_o), "T_pc": np.concatenate(T_pc),
            "mask": np.concatenate(mask).astype(bool), "object_id": np.concatenate(obj).astype(np.int64)}


class SkillDataset(Dataset):
    r"""All samples of one or more dataset folders as network inputs and targets.

    Every item is a dict of tensors: ``x_bar`` :math:`(N, 6)` float32, ``T_o``
    :math:`(7,)`, ``T_pc`` :math:`(A, 7)`, ``mask`` :math:`(N,)` float32 (1 for points
    that end on the support surface), ``centroid`` :math:`(3,)` and ``object_id``. The
    stacked tensors are in :attr:`tensors` for fast batching.

    Args:
        root (str or Path, or a list of them): Dataset folder(s) (``manifest.json`` and
            shards) or training views (``*.view.npz``, :mod:`~rpo_framework.datagen.view`:
            the same samples and data hash as their folder). Several folders (e.g. runs with different ``--size-range``) must hold
            the same skill, arms, cloud size and mask threshold; their samples are
            concatenated and the object ids of folder ``i`` offset by
            ``i * OBJECT_ID_STRIDE`` so that objects stay distinct in the split.
        reflect (bool, optional): Mirror every sample (:func:`reflect_sample`), e.g. to
            train ``pull_left`` from ``pull_right`` data; :attr:`skill` and :attr:`arms`
            are then the mirrored ones. (default: :obj:`False`)
        verify (bool, optional): Check every shard's sha256 against the manifest.
            (default: :obj:`True`)

    Raises:
        RpoError: when a folder is not a dataset, a shard is missing or corrupt, the
            samples are empty or inconsistent, or the folders do not fit together.
    """

    def __init__(self, root: str | Path | Sequence[str | Path], reflect: bool = False, verify: bool = True):
        super().__init__()
        roots = [Path(r) for r in ([root] if isinstance(root, (str, Path)) else root)]
        if not roots:
            raise RpoError("no dataset folder given")
        self.roots: list[Path] = roots
        self.root = roots[0]
        parts = [_load_folder(r, verify) for r in roots]
        first = parts[0]
        for p in parts[1:]:
            for what, key in (("skill", "skill"), ("arms", "arms")):
                if p[key] != first[key]:
                    raise RpoError(f"{p['root']}: {what} {p[key]!r} differs from {first['root']}'s {first[key]!r}")
            if p["points"].shape[1] != first["points"].shape[1]:
                raise RpoError(f"{p['root']}: clouds of {p['points'].shape[1]} points, {first['root']} has "
                               f"{first['points'].shape[1]}")
            if p["manifest"].get("mask_threshold") != first["manifest"].get("mask_threshold"):
                raise RpoError(f"{p['root']}: mask threshold {p['manifest'].get('mask_threshold')} differs from "
                               f"{first['root']}'s {first['manifest'].get('mask_threshold')}")
        self.manifest: dict[str, Any] = first["manifest"]
        self._parts = [{"path": str(p["root"].resolve()), "manifest_sha256": p["sha256"], "samples": len(p["points"]),
                        "objects": int(len(np.unique(p["object_id"]))),
                        "size_range": p["manifest"].get("size_range")} for p in parts]
        self.manifest_sha256 = first["sha256"] if len(parts) == 1 else \
            hashlib.sha256(",".join(p["sha256"] for p in parts).encode()).hexdigest()
        self.reflected = bool(reflect)
        source_arms = first["arms"]
        self.source_skill = first["skill"]
        P = np.concatenate([p["points"] for p in parts])
        To = np.concatenate([p["T_o"] for p in parts])
        Tpc = np.concatenate([p["T_pc"] for p in parts])
        M = np.concatenate([p["mask"] for p in parts])
        obj = np.concatenate([p["object_id"] + i * OBJECT_ID_STRIDE for i, p in enumerate(parts)])
        arms = source_arms
        if self.reflected:
            P, To, Tpc = reflect_points(P), reflect_subgoal(To), reflect_contact(Tpc)
            mirrored = [mirror_arm(a) for a in source_arms]
            arms = [a for a in ARMS if a in mirrored]
            Tpc = Tpc[:, [mirrored.index(a) for a in arms]]
        self.skill = mirror_skill(self.source_skill) if self.reflected else self.source_skill
        self.arms: list[str] = arms
        self.n_points = int(P.shape[1])
        c = P.mean(axis=1)
        self.tensors: dict[str, torch.Tensor] = {
            "x_bar": torch.as_tensor(centered_features(P), dtype=torch.float32),
            "T_o": torch.as_tensor(subgoal_to_centred(To, c), dtype=torch.float32),
            "T_pc": torch.as_tensor(contact_to_centred(Tpc, c[:, None, :]), dtype=torch.float32),
            "mask": torch.as_tensor(M, dtype=torch.float32),
            "centroid": torch.as_tensor(c, dtype=torch.float32),
            "object_id": torch.as_tensor(obj, dtype=torch.long),
        }

    def __len__(self) -> int:
        return int(self.tensors["x_bar"].size(0))

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {k: v[i] for k, v in self.tensors.items()}

    @property
    def object_ids(self) -> np.ndarray:
        return self.tensors["object_id"].numpy()

    def describe(self) -> dict[str, Any]:
        """What a checkpoint records about its training data (with several folders, the
        ``manifest_sha256`` is that of their manifests' hashes and ``datasets`` lists each)."""
        info = {
            "path": self._parts[0]["path"] if len(self._parts) == 1 else [p["path"] for p in self._parts],
            "manifest_sha256": self.manifest_sha256,
            "source_skill": self.source_skill,
            "reflected": self.reflected,
            "samples": len(self),
            "objects": int(len(np.unique(self.object_ids))),
            "n_points": self.n_points,
            "mask_threshold": self.manifest.get("mask_threshold"),
            "format_version": self.manifest.get("format_version"),
        }
        if len(self._parts) > 1:
            info["datasets"] = [dict(p) for p in self._parts]
        return info

    def __repr__(self) -> str:
        where = self.root if len(self.roots) == 1 else [str(r) for r in self.roots]
        return (f"{self.__class__.__name__}({where}, skill={self.skill}, arms={self.arms}, samples={len(self)}, "
                f"reflected={self.reflected})")


def split_by_object(dataset: SkillDataset, val_fraction: float, seed: int = 0) -> tuple[Subset, Subset]:
    r"""Train/validation subsets such that no object id is in both.

    ``round(val_fraction * objects)`` objects (at least one when ``val_fraction > 0``)
    are drawn for validation with ``numpy.random.default_rng(seed)``.

    Raises:
        RpoError: when ``val_fraction`` is outside :math:`[0, 1)` or a validation split is
            asked of a dataset with a single object.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise RpoError(f"val_fraction must be in [0, 1), got {val_fraction}")
    ids = dataset.object_ids
    objects = np.unique(ids)
    n_val = 0
    if val_fraction > 0:
        if len(objects) < 2:
            raise RpoError(f"{dataset.root}: a validation split needs at least 2 objects, the dataset has "
                           f"{len(objects)}; use val_fraction=0")
        n_val = int(min(max(1, round(val_fraction * len(objects))), len(objects) - 1))
    val_objects = np.random.default_rng(seed).permutation(objects)[:n_val]
    is_val = np.isin(ids, val_objects)
    return (Subset(dataset, np.flatnonzero(~is_val).tolist()), Subset(dataset, np.flatnonzero(is_val).tolist()))


def stack(dataset: SkillDataset, indices: Sequence[int] | None = None) -> dict[str, torch.Tensor]:
    """The tensors of ``indices`` (all samples when ``None``), stacked."""
    if indices is None:
        return dict(dataset.tensors)
    idx = torch.as_tensor(list(indices), dtype=torch.long)
    return {k: v[idx] for k, v in dataset.tensors.items()}
