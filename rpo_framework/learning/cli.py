"""``rpo train``: the command-line front of :func:`rpo_framework.learning.train.train`.

:func:`train_command` checks its options before torch is imported, so bad input fails
fast with an :class:`~rpo_framework.errors.RpoError`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from ..errors import RpoError
from . import VARIANTS, default_run_dir, mirror_skill


def _check_folder(data: Path, skill: str) -> None:
    from ..datagen.view import is_view, read_view

    if is_view(data):  # a training view (rpo datagen --export-view)
        recorded = read_view(data)[1]["manifest"].get("skill", "")
    else:
        if not data.is_dir():
            raise RpoError(f"data folder {data} does not exist")
        manifest = data / "manifest.json"
        if not manifest.is_file():
            raise RpoError(f"{data} is not a dataset folder (no manifest.json); make one with 'rpo datagen'")
        try:
            recorded = json.loads(manifest.read_text()).get("skill", "")
        except (OSError, json.JSONDecodeError) as exc:
            raise RpoError(f"{manifest}: unreadable ({exc})") from None
    if skill not in (recorded, mirror_skill(recorded)):
        raise RpoError(f"{data} holds data of skill {recorded!r}; it can train {recorded!r}"
                       + (f" or {mirror_skill(recorded)!r}" if mirror_skill(recorded) != recorded else "")
                       + f", not {skill!r}")


def train_command(skill: str, model: str = "joint_mask", data: str | Path | Sequence[str | Path] | None = None,
                  out: str | Path | None = None, epochs: int = 100, batch_size: int = 64, resume: bool = False,
                  seed: int = 0, lr: float = 1e-3, val_fraction: float = 0.1, patience: int = 10,
                  progress: bool = True, threads: int | None = None, loss_weights: Sequence[str] | dict | None = None,
                  init_from: str | Path | None = None):
    """Train ``model`` for ``skill`` on the dataset folder or training view ``data`` (or
    several, whose samples are concatenated: :class:`~rpo_framework.learning.data.SkillDataset`); returns the
    :class:`~rpo_framework.learning.train.TrainResult`.

    ``threads`` sets torch's intra-op threads (default: the CPUs available).
    ``loss_weights`` overrides :class:`~rpo_framework.learning.losses.LossWeights`, as a
    mapping or as ``KEY=VALUE`` strings (``rpo train --loss kl=0.1``).
    ``out`` defaults to the run folder the samplers load by default,
    ``<models>/<model>/<skill>`` (:func:`rpo_framework.learning.default_run_dir`).
    The dataset must be of ``skill`` or of its mirror image (``pull_right`` data train
    ``pull_left`` through the y -> -y reflection).

    Raises:
        RpoError: missing/invalid data folder, unknown variant or skill mismatch, bad
            numbers, an existing run in ``out`` without ``resume``.
    """
    if model not in VARIANTS:
        raise RpoError(f"unknown model {model!r}; choose one of {', '.join(VARIANTS)}")
    if not skill:
        raise RpoError("--skill is required")
    if data is None or (not isinstance(data, (str, Path)) and len(data) == 0):
        raise RpoError("--data is required: a dataset folder written by 'rpo datagen'")
    folders = [Path(d) for d in ([data] if isinstance(data, (str, Path)) else data)]
    for folder in folders:
        _check_folder(folder, skill)
    data = folders[0] if len(folders) == 1 else folders
    if epochs < 1:
        raise RpoError(f"--epochs must be >= 1, got {epochs}")
    if batch_size < 1:
        raise RpoError(f"--batch-size must be >= 1, got {batch_size}")
    if threads is not None and threads < 1:
        raise RpoError(f"--threads must be >= 1, got {threads}")
    if not 0.0 <= val_fraction < 1.0:
        raise RpoError(f"the validation fraction must be in [0, 1), got {val_fraction}")
    out = Path(out) if out is not None else default_run_dir(model, skill)
    if resume and not (out / "last.json").is_file():
        raise RpoError(f"--resume: {out} holds no run to resume (no last.json)")

    weights = _parse_weights(loss_weights)

    from .train import train

    return train(skill, model, data, out, epochs=epochs, batch_size=batch_size, lr=lr, val_fraction=val_fraction,
                 patience=patience, seed=seed, resume=resume, progress=progress, num_threads=threads,
                 loss_weights=weights, init_from=init_from)


def _parse_weights(values: Sequence[str] | dict | None) -> dict[str, float] | None:
    if not values:
        return None
    if isinstance(values, dict):
        return {str(k): float(v) for k, v in values.items()}
    from .losses import LossWeights

    known = sorted(LossWeights().as_dict())
    out: dict[str, float] = {}
    for item in values:
        key, sep, val = str(item).partition("=")
        if not sep or key.strip() not in known:
            raise RpoError(f"--loss takes KEY=VALUE with KEY one of {', '.join(known)}; got {item!r}")
        try:
            out[key.strip()] = float(val)
        except ValueError:
            raise RpoError(f"--loss {key.strip()}: {val!r} is not a number") from None
    return out
