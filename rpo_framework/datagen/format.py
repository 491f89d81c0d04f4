"""The on-disk format of training data: atomic ``.npz`` shards plus a JSON manifest.

A dataset folder holds ``manifest.json`` and shards ``shard-00000.npz``, ... Each shard is
written to a temporary name and renamed, so a shard either exists whole or not at all.
Arrays in a shard (S samples, N = 100 downsampled points):

============================  =================  =============================================
key                           shape / dtype      meaning
============================  =================  =============================================
``points_ds``                 (S, N, 3) float32  observed cloud before the skill, downsampled
``dense_points``              (P, 3) float32     all samples' dense clouds, concatenated
``dense_offsets``             (S + 1,) int64     sample i's dense cloud is rows [o[i], o[i+1])
``T_o``                       (S, 4, 4) float64  achieved object transform (world frame)
``T_o_requested``             (S, 4, 4) float64  the subgoal that was asked for
``T_pc``                      (S, A, 4, 4)       contact pose per arm used (A = 1 or 2, order
                                                 in ``arms``)
``mask``                      (S, N) bool        points of ``points_ds`` that end within
                                                 ``mask_threshold`` of the support surface
``surface_index``             (S,) int64         row of ``surface_points_offsets`` for the
                                                 support surface's cloud
``surface_points``            (Q, 3) float32     surface clouds, concatenated
``surface_offsets``           (K + 1,) int64
``object_id``                 (S,) int64         distinct cuboid id
``object_size``               (S, 3) float64
``seed``                      (S,) int64         seed of the attempt that produced the sample
``meta``                      0-d str            JSON: skill, arms, code version, mask threshold,
                                                 seeds of the shard, shard index
============================  =================  =============================================

``manifest.json``: ``{"skill", "arms", "format_version", "mask_threshold", "shards":
[{"file", "samples", "sha256", "seeds"}], "samples", "attempts", "stats"}``.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

FORMAT_VERSION = 1
#: A point of the cloud is in X_mask when it ends within this distance (m) of the surface.
MASK_THRESHOLD = 0.006


@dataclass
class Sample:
    """One kept skill execution."""

    points: np.ndarray  # (M, 3) dense observed cloud
    points_ds: np.ndarray  # (N, 3)
    T_o: np.ndarray  # achieved
    T_o_requested: np.ndarray
    T_pc: dict[str, np.ndarray]
    mask: np.ndarray  # (N,) bool
    surface_points: np.ndarray  # (K, 3)
    object_id: int
    object_size: np.ndarray
    seed: int
    info: dict[str, Any] = field(default_factory=dict)


def write_shard(path: Path, samples: Sequence[Sample], arms: Sequence[str], meta: dict[str, Any]) -> str:
    """Write ``samples`` atomically to ``path`` (.npz); returns the file's sha256."""
    path = Path(path)
    S = len(samples)
    dense = [np.asarray(s.points, np.float32) for s in samples]
    offsets = np.concatenate([[0], np.cumsum([len(d) for d in dense])]).astype(np.int64)
    # surfaces: deduplicate identical clouds (the table is the same for most samples)
    surf_list: list[np.ndarray] = []
    surf_keys: dict[bytes, int] = {}
    surface_index = np.zeros(S, np.int64)
    for i, s in enumerate(samples):
        sp = np.asarray(s.surface_points, np.float32)
        key = hashlib.sha1(sp.tobytes()).digest()
        if key not in surf_keys:
            surf_keys[key] = len(surf_list)
            surf_list.append(sp)
        surface_index[i] = surf_keys[key]
    s_off = np.concatenate([[0], np.cumsum([len(x) for x in surf_list])]).astype(np.int64)
    arrays = {
        "points_ds": np.stack([np.asarray(s.points_ds, np.float32) for s in samples]) if S else np.zeros((0, 0, 3), np.float32),
        "dense_points": np.concatenate(dense) if S else np.zeros((0, 3), np.float32),
        "dense_offsets": offsets,
        "T_o": np.stack([s.T_o for s in samples]) if S else np.zeros((0, 4, 4)),
        "T_o_requested": np.stack([s.T_o_requested for s in samples]) if S else np.zeros((0, 4, 4)),
        "T_pc": np.stack([np.stack([s.T_pc[a] for a in arms]) for s in samples]) if S else np.zeros((0, len(arms), 4, 4)),
        "mask": np.stack([np.asarray(s.mask, bool) for s in samples]) if S else np.zeros((0, 0), bool),
        "surface_index": surface_index,
        "surface_points": np.concatenate(surf_list) if surf_list else np.zeros((0, 3), np.float32),
        "surface_offsets": s_off,
        "object_id": np.array([s.object_id for s in samples], np.int64),
        "object_size": np.array([s.object_size for s in samples], np.float64).reshape(S, 3),
        "seed": np.array([s.seed for s in samples], np.int64),
        "meta": np.array(json.dumps({**meta, "arms": list(arms), "format_version": FORMAT_VERSION})),
    }
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return sha256_of(path)


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_shard(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays of a shard (loaded without pickle) and its metadata."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    return arrays, meta


def iter_samples(path: Path) -> Iterator[Sample]:
    """The samples of one shard as :class:`Sample` objects."""
    a, meta = read_shard(path)
    arms = meta["arms"]
    for i in range(len(a["seed"])):
        o, s = a["dense_offsets"], a["surface_offsets"]
        k = a["surface_index"][i]
        yield Sample(points=a["dense_points"][o[i]:o[i + 1]], points_ds=a["points_ds"][i], T_o=a["T_o"][i],
                     T_o_requested=a["T_o_requested"][i], T_pc={arm: a["T_pc"][i, j] for j, arm in enumerate(arms)},
                     mask=a["mask"][i], surface_points=a["surface_points"][s[k]:s[k + 1]],
                     object_id=int(a["object_id"][i]), object_size=a["object_size"][i], seed=int(a["seed"][i]))


def read_manifest(folder: Path) -> dict[str, Any]:
    path = Path(folder) / "manifest.json"
    if not path.is_file():
        from ..errors import RpoError

        raise RpoError(f"{folder}: not a dataset (no manifest.json)")
    return json.loads(path.read_text())


def write_manifest(folder: Path, manifest: dict[str, Any]) -> None:
    path = Path(folder) / "manifest.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest, indent=2))
    os.replace(tmp, path)


def shard_paths(folder: Path) -> list[Path]:
    return [Path(folder) / s["file"] for s in read_manifest(folder)["shards"]]
