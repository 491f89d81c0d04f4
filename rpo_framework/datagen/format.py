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

A *compact* dataset (``rpo datagen --compact``; ``"compact": true`` in the manifest) has
the same keys, but each sample's dense cloud is its downsampled cloud and each surface
cloud is thinned to at most :data:`COMPACT_SURFACE_POINTS` points: about 4.5 kB per
sample instead of 143 kB, small enough to commit, and every reader works unchanged
(training reads only the downsampled cloud, mask and poses).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from ..errors import RpoError

FORMAT_VERSION = 1
#: A point of the cloud is in X_mask when it ends within this distance (m) of the surface.
MASK_THRESHOLD = 0.006
#: A compact shard keeps at most this many points of each surface cloud (evenly strided).
COMPACT_SURFACE_POINTS = 256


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


def write_shard(path: Path, samples: Sequence[Sample], arms: Sequence[str], meta: dict[str, Any],
                compact: bool = False) -> str:
    """Write ``samples`` atomically to ``path`` (.npz); returns the file's sha256."""
    return write_bytes(path, shard_bytes(samples, arms, meta, compact=compact))


def _thin(points: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` rows of ``points``, evenly strided (deterministic)."""
    if len(points) <= n:
        return points
    return points[np.linspace(0, len(points) - 1, n).round().astype(np.int64)]


def shard_bytes(samples: Sequence[Sample], arms: Sequence[str], meta: dict[str, Any], compact: bool = False) -> bytes:
    """The bytes of the ``.npz`` shard file of ``samples`` (what :func:`write_shard` writes;
    a Ray worker returns them to the driver, which writes them with :func:`write_bytes`).
    ``compact``: the dense clouds are the downsampled ones and the surface clouds are
    thinned (see the module doc)."""
    S = len(samples)
    dense = [np.asarray(s.points_ds if compact else s.points, np.float32) for s in samples]
    offsets = np.concatenate([[0], np.cumsum([len(d) for d in dense])]).astype(np.int64)
    # surfaces: deduplicate identical clouds (the table is the same for most samples)
    surf_list: list[np.ndarray] = []
    surf_keys: dict[bytes, int] = {}
    surface_index = np.zeros(S, np.int64)
    for i, s in enumerate(samples):
        sp = np.asarray(s.surface_points, np.float32)
        if compact:
            sp = _thin(sp, COMPACT_SURFACE_POINTS)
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
        "meta": np.array(json.dumps({**meta, "arms": list(arms), "format_version": FORMAT_VERSION,
                                     "compact": bool(compact)})),
    }
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def write_bytes(path: Path, data: bytes) -> str:
    """Write ``data`` atomically to ``path`` (a temporary name, fsync, rename: the file
    exists whole or not at all); returns the sha256 of the file as written."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return sha256_of(path)


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except OSError as exc:
        raise RpoError(f"{path}: cannot be read ({_os_reason(exc)})") from None
    return h.hexdigest()


# ------------------------------------------------------------------------- reading, checked
#
# Everything read from a dataset folder is checked before use: a truncated or corrupt
# shard, a manifest that is not this format's JSON, raise one RpoError naming the file.

#: Manifests larger than this are refused (a real one is a few hundred kB).
MAX_MANIFEST_BYTES = 64 << 20

_SHARD_FLOATS = ("points_ds", "dense_points", "T_o", "T_o_requested", "T_pc", "surface_points", "object_size")
_SHARD_INTS = ("dense_offsets", "surface_index", "surface_offsets", "object_id", "seed")


def _os_reason(exc: OSError) -> str:
    if isinstance(exc, PermissionError):
        return "permission denied"
    if isinstance(exc, IsADirectoryError):
        return "a directory, not a file"
    return exc.strerror or str(exc) or type(exc).__name__


def _shard_problems(a: dict[str, np.ndarray], meta: Any) -> list[str]:
    """What is wrong with the arrays and metadata of a shard (empty when nothing)."""
    missing = [k for k in (*_SHARD_FLOATS, *_SHARD_INTS, "mask") if k not in a]
    if missing:
        return [f"missing arrays {', '.join(missing)}"]
    if not isinstance(meta, dict):
        return ["meta is not a JSON object"]
    arms = meta.get("arms")
    if not isinstance(arms, list) or not arms or not all(isinstance(x, str) for x in arms):
        return [f"meta has no list of arms (got {arms!r:.60})"]
    problems = []
    for k in _SHARD_FLOATS:
        if a[k].dtype.kind not in "fiu":
            problems.append(f"{k}: {a[k].dtype} is not a number type")
        elif a[k].size and not np.all(np.isfinite(a[k])):
            problems.append(f"{k}: holds nan or inf")
    for k in _SHARD_INTS:
        if a[k].dtype.kind not in "iu" or a[k].ndim != 1:
            problems.append(f"{k}: expected a 1-d integer array, got {a[k].dtype} {a[k].shape}")
    if a["mask"].dtype.kind != "b":
        problems.append(f"mask: expected booleans, got {a['mask'].dtype}")
    if problems:
        return problems
    S = len(a["seed"])
    N = a["points_ds"].shape[1] if a["points_ds"].ndim == 3 else -1
    shapes = {"points_ds": (S, N, 3), "T_o": (S, 4, 4), "T_o_requested": (S, 4, 4), "T_pc": (S, len(arms), 4, 4),
              "mask": (S, N), "object_id": (S,), "object_size": (S, 3), "surface_index": (S,),
              "dense_offsets": (S + 1,), "dense_points": (len(a["dense_points"]), 3),
              "surface_points": (len(a["surface_points"]), 3)}
    for k, shape in shapes.items():
        if a[k].shape != shape:
            problems.append(f"{k}: shape {a[k].shape}, expected {shape} for {S} samples")
    if problems:
        return problems
    for k, points in (("dense_offsets", "dense_points"), ("surface_offsets", "surface_points")):
        o = a[k]
        if len(o) < 1 or o[0] != 0 or o[-1] != len(a[points]) or np.any(np.diff(o) < 0):
            problems.append(f"{k}: not offsets into the {len(a[points])} rows of {points}")
    if S and (a["surface_index"].min() < 0 or a["surface_index"].max() >= len(a["surface_offsets"]) - 1):
        problems.append("surface_index: rows outside surface_offsets")
    return problems


def read_shard(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays of a shard (loaded without pickle) and its metadata.

    Raises:
        RpoError: naming the file, when it is missing, unreadable, not an ``.npz`` archive
            (truncated, corrupt) or not a shard of this format (arrays missing or of the
            wrong shape, numbers that are not finite).
    """
    path = Path(path)
    if not path.exists():
        raise RpoError(f"{path}: dataset shard not found")
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as exc:
        raise RpoError(f"{path}: cannot read the dataset shard ({_os_reason(exc)})") from None
    if head != b"PK\x03\x04":
        raise RpoError(f"{path}: not a dataset shard (not an .npz archive{'; the file is empty' if not head else ''})")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile, zlib, numpy's format parser: any of them on torn bytes
        raise RpoError(f"{path}: corrupt or truncated dataset shard ({type(exc).__name__}: {str(exc)[:120]})") from None
    meta_arr = arrays.pop("meta", None)
    if meta_arr is None or meta_arr.shape != () or meta_arr.dtype.kind != "U":
        raise RpoError(f"{path}: not a dataset shard (no meta string)")
    try:
        meta = json.loads(str(meta_arr))
    except (ValueError, RecursionError) as exc:
        raise RpoError(f"{path}: the shard's meta is not JSON ({str(exc)[:120]})") from None
    problems = _shard_problems(arrays, meta)
    if problems:
        raise RpoError(f"{path}: not a valid dataset shard", problems)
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


def _is_count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _manifest_problems(m: Any) -> list[str]:
    """What is wrong with a manifest's structure (empty when nothing)."""
    if not isinstance(m, dict):
        return [f"expected a JSON object, got {type(m).__name__}"]
    problems = []
    if not isinstance(m.get("skill"), str) or not m.get("skill"):
        problems.append("skill: expected a skill name")
    arms = m.get("arms", [])
    if not isinstance(arms, list) or not all(isinstance(a, str) for a in arms):
        problems.append("arms: expected a list of arm names")
    fv = m.get("format_version", FORMAT_VERSION)
    if not _is_count(fv):
        problems.append("format_version: expected an integer")
    elif fv > FORMAT_VERSION:
        problems.append(f"format_version: {fv} is newer than this rpo reads ({FORMAT_VERSION})")
    if "compact" in m and not isinstance(m["compact"], bool):
        problems.append("compact: expected true or false")
    for k in ("seed", "shard_size", "samples", "attempts"):
        if k in m and not _is_count(m[k]):
            problems.append(f"{k}: expected a non-negative integer")
    if "mask_threshold" in m and not (_is_number(m["mask_threshold"]) and m["mask_threshold"] > 0):
        problems.append("mask_threshold: expected a positive number")
    if "size_range" in m and not (isinstance(m["size_range"], list) and len(m["size_range"]) == 2
                                  and all(_is_number(x) for x in m["size_range"])):
        problems.append("size_range: expected two numbers")
    for k in ("stats", "oracle_settings"):
        if k in m and not isinstance(m[k], dict):
            problems.append(f"{k}: expected a JSON object")
    stats = m.get("stats") if isinstance(m.get("stats"), dict) else {}
    for k, v in stats.items():
        if k == "failures":
            if not (isinstance(v, dict) and all(_is_number(x) for x in v.values())):
                problems.append("stats.failures: expected counts")
        elif not _is_number(v):
            problems.append(f"stats.{k}: expected a number")
    shards = m.get("shards")
    if not isinstance(shards, list):
        return problems + ["shards: expected a list"]
    for i, e in enumerate(shards):
        if not isinstance(e, dict):
            problems.append(f"shards.{i}: expected a JSON object")
            continue
        f = e.get("file")
        if not isinstance(f, str) or f in ("", ".", "..") or Path(f).name != f or "\x00" in f:
            problems.append(f"shards.{i}.file: expected a file name in the dataset folder (got {f!r:.60})")
        if not _is_count(e.get("samples")):
            problems.append(f"shards.{i}.samples: expected a non-negative integer")
        if not isinstance(e.get("sha256"), str):
            problems.append(f"shards.{i}.sha256: expected a hex digest")
        if "shard" in e and not _is_count(e["shard"]):
            problems.append(f"shards.{i}.shard: expected a non-negative integer")
        if "stats" in e and not isinstance(e["stats"], dict):
            problems.append(f"shards.{i}.stats: expected a JSON object")
        if len(problems) > 20:
            break
    return problems


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def read_manifest(folder: Path) -> dict[str, Any]:
    """The manifest of a dataset folder, checked for its structure.

    Raises:
        RpoError: naming the folder or file, when it is not a dataset folder, the manifest
            cannot be read, is not UTF-8 JSON (truncated, binary) or not this format's.
    """
    folder = Path(folder)
    path = folder / "manifest.json"
    if folder.exists() and not folder.is_dir():
        raise RpoError(f"{folder}: not a dataset folder (a file, not a directory)")
    if path.is_dir():
        raise RpoError(f"{path}: a directory, not a dataset manifest")
    if not path.is_file():
        raise RpoError(f"{folder}: not a dataset (no manifest.json)")
    try:
        size = path.stat().st_size
        if size > MAX_MANIFEST_BYTES:
            raise RpoError(f"{path}: too large for a dataset manifest ({size / 2**20:.0f} MiB)")
        data = path.read_bytes()
    except OSError as exc:
        raise RpoError(f"{path}: cannot read the dataset manifest ({_os_reason(exc)})") from None
    try:
        manifest = json.loads(data.decode("utf-8"), parse_constant=_no_constant)
    except UnicodeDecodeError as exc:
        raise RpoError(f"{path}: not a dataset manifest (not UTF-8 text: byte 0x{data[exc.start]:02x} at offset "
                       f"{exc.start})") from None
    except (ValueError, RecursionError) as exc:
        why = "empty file" if not data.strip() else (str(exc)[:120] or type(exc).__name__)
        raise RpoError(f"{path}: not a dataset manifest (not valid JSON: {why}; truncated?)") from None
    problems = _manifest_problems(manifest)
    if problems:
        raise RpoError(f"{path}: not a valid dataset manifest", problems)
    return manifest


def write_manifest(folder: Path, manifest: dict[str, Any]) -> None:
    path = Path(folder) / "manifest.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest, indent=2))
    os.replace(tmp, path)


def shard_paths(folder: Path) -> list[Path]:
    return [Path(folder) / s["file"] for s in read_manifest(folder)["shards"]]
