"""Learned skill samplers: CVAE models over point clouds, their data, training and checkpoints.

Submodules (each imports torch, so they are loaded on first use; ``import
rpo_framework.learning`` alone stays cheap):

* :mod:`.models` -- :class:`GATCVAE` (``joint_mask``, ``joint_trans``),
  :class:`IndepGATCVAE` (``indep_mask``), :class:`PointNetCVAE` (``pointnet``);
* :mod:`.ops` -- torch farthest point sampling and radius grouping;
* :mod:`.losses` -- the CVAE loss terms;
* :mod:`.data` -- :class:`SkillDataset` over an ``rpo datagen`` folder, the centred
  pose frame, the mirror reflection;
* :mod:`.checkpoint` -- weights plus JSON model card, checked on load;
* :mod:`.train` -- :func:`train`; :mod:`.cli` -- :func:`train_command` behind ``rpo train``.

Checkpoints live in run folders ``<models>/<variant>/<skill>/`` (``best.json`` and its
weights); ``<models>`` is :func:`default_models_dir`.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from typing import Any

#: Environment variable naming the default folder of trained models.
MODELS_ENV = "RPO_MODELS_DIR"

_EXPORTS = {
    "GATCVAE": "models", "IndepGATCVAE": "models", "PointNetCVAE": "models", "PoseCVAE": "models",
    "MODEL_VARIANTS": "models", "build_model": "models",
    "LossWeights": "losses", "cvae_loss": "losses",
    "SkillDataset": "data", "split_by_object": "data", "reflect_sample": "data",
    "save_checkpoint": "checkpoint", "load_checkpoint": "checkpoint", "read_card": "checkpoint",
    "train": "train", "TrainResult": "train",
    "train_command": "cli",
    "farthest_point_sample": "ops", "radius": "ops",
}

#: Model variants (names of ``rpo train --model`` and the samplers' ``variant`` setting).
VARIANTS = ("joint_mask", "joint_trans", "indep_mask", "pointnet")


def default_models_dir() -> Path:
    """Where trained models are looked for by default: ``$RPO_MODELS_DIR`` when set, else
    ``models/`` at the root of the source checkout (next to ``rpo_framework/``)."""
    env = os.environ.get(MODELS_ENV)
    if env:
        return Path(env).expanduser()
    return Path(__file__).resolve().parents[2] / "models"


def default_run_dir(variant: str, skill: str, models_dir: str | Path | None = None) -> Path:
    """The run folder of a variant's model of a skill: ``<models>/<variant>/<skill>``."""
    return Path(models_dir if models_dir is not None else default_models_dir()) / variant / skill


def mirror_skill(skill: str) -> str:
    """The skill's mirror image under y -> -y: ``pull_right`` <-> ``pull_left``; a skill
    without a side in its name (``grasp_reorient``) is its own mirror."""
    return "_".join({"left": "right", "right": "left"}.get(p, p) for p in skill.split("_"))


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f".{module}", __name__), name)


__all__ = ["MODELS_ENV", "VARIANTS", "default_models_dir", "default_run_dir", "mirror_skill", *_EXPORTS]
