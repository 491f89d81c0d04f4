"""Training views: what training reads of a dataset, in one small file.

A dataset folder (:mod:`~rpo_framework.datagen.format`) holds about 143 KB per sample,
mostly the dense observed cloud and the surface clouds, which training never reads. A
*training view* keeps only what :class:`~rpo_framework.learning.data.SkillDataset` reads,
in one compressed ``.npz`` (about 1.3 MB per 1,000 samples), so that it can be committed
(``datasets/<skill>.view.npz``) and training can run on a machine without ``data/``:

====================  ==================  ============================================
key                   shape / dtype       meaning (as in the shards)
====================  ==================  ============================================
``points_ds``         (S, N, 3) float32   observed cloud before the skill, downsampled
``T_o``               (S, 4, 4) float64   achieved object transform (world frame)
``T_pc``              (S, A, 4, 4)        contact pose per arm (order in ``arms``)
``mask``              (S, N) bool         points that end on the support surface
``object_id``         (S,) int64          distinct cuboid id
``object_size``       (S, 3) float64
``seed``              (S,) int64          attempt seed that produced the sample
``meta``              0-d str             JSON: the dataset's whole ``manifest.json``
                                          and its sha256 (``manifest_sha256``)
====================  ==================  ============================================

Samples are in manifest order, shard by shard, exactly as ``SkillDataset`` reads the
folder, and the view carries the manifest's sha256: a model trained on the view records
the same data hash as one trained on the folder (tested).

    rpo datagen --export-view data/grasp_reorient --out datasets/grasp_reorient.view.npz
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RpoError
from .format import read_manifest, read_shard, sha256_of, write_bytes

#: The suffix of a training view file.
VIEW_SUFFIX = ".view.npz"
_KEYS = ("points_ds", "T_o", "T_pc", "mask", "object_id", "object_size", "seed")
#: A view larger than this is refused on reading (a 20,000-sample view is about 30 MB).
MAX_VIEW_BYTES = 512 * 2**20


def is_view(path: str | Path) -> bool:
    """Whether ``path`` names a training view (a file ending in ``.view.npz``)."""
    return str(path).endswith(VIEW_SUFFIX)


def export_view(folder: str | Path, out: str | Path) -> dict[str, Any]:
    """Write the training view of dataset ``folder`` to ``out`` (atomically); returns
    ``{"path", "samples", "bytes", "manifest_sha256"}``.

    Every shard is checked against the manifest's sha256 first.

    Raises:
        RpoError: when the folder is not a dataset, a shard is missing or corrupt, the
            dataset is empty, or ``out`` does not end in ``.view.npz``.
    """
    folder, out = Path(folder), Path(out)
    if not is_view(out):
        raise RpoError(f"{out}: a training view's name must end in {VIEW_SUFFIX}")
    manifest = read_manifest(folder)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in _KEYS}
    for entry in manifest["shards"]:
        path = folder / entry["file"]
        if not path.is_file():
            raise RpoError(f"{folder}: shard {entry['file']} listed in manifest.json is missing")
        if entry.get("sha256") and sha256_of(path) != entry["sha256"]:
            raise RpoError(f"{path}: sha256 does not match manifest.json (corrupt or replaced shard)")
        a, _ = read_shard(path)
        if len(a["seed"]) == 0:
            continue
        for k in _KEYS:
            parts[k].append(a[k])
    if not parts["seed"]:
        raise RpoError(f"{folder}: the dataset has no samples")
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    arrays["points_ds"] = arrays["points_ds"].astype(np.float32)
    arrays["mask"] = arrays["mask"].astype(bool)
    sha = hashlib.sha256((folder / "manifest.json").read_bytes()).hexdigest()
    arrays["meta"] = np.array(json.dumps({"manifest": manifest, "manifest_sha256": sha}))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_bytes(out, buf.getvalue())
    return {"path": str(out), "samples": int(len(arrays["seed"])), "bytes": len(buf.getvalue()),
            "manifest_sha256": sha}


def read_view(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and the metadata (``manifest``, ``manifest_sha256``) of a training view.

    Raises:
        RpoError: naming the file, when it cannot be read, is not a view, or its arrays do
            not fit together.
    """
    path = Path(path)
    if not path.is_file():
        raise RpoError(f"{path}: no such training view")
    if path.stat().st_size > MAX_VIEW_BYTES:
        raise RpoError(f"{path}: too large for a training view ({path.stat().st_size / 2**20:.0f} MiB)")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in (*_KEYS, "meta") if k not in z.files]
            if missing:
                raise RpoError(f"{path}: not a training view (no {', '.join(missing)})")
            arrays = {k: z[k] for k in _KEYS}
            meta = json.loads(str(z["meta"]))
    except RpoError:
        raise
    except Exception as exc:  # zip, npy or JSON errors of a damaged file
        raise RpoError(f"{path}: not a readable training view ({type(exc).__name__}: {str(exc)[:120]})") from None
    S = len(arrays["seed"])
    pts = arrays["points_ds"]
    A = len(meta.get("manifest", {}).get("arms") or [])
    shapes = {"points_ds": (S, pts.shape[1] if pts.ndim == 3 else -1, 3), "T_o": (S, 4, 4), "T_pc": (S, A, 4, 4),
              "mask": (S, pts.shape[1] if pts.ndim == 3 else -1), "object_id": (S,), "object_size": (S, 3),
              "seed": (S,)}
    bad = [f"{k} has shape {arrays[k].shape}, expected {v}" for k, v in shapes.items() if arrays[k].shape != v]
    if bad or "manifest_sha256" not in meta:
        raise RpoError(f"{path}: not a valid training view", bad or ["no manifest_sha256 in meta"])
    for k in ("points_ds", "T_o", "T_pc"):
        if not np.all(np.isfinite(arrays[k])):
            raise RpoError(f"{path}: {k} holds NaN or infinite values")
    return arrays, meta
