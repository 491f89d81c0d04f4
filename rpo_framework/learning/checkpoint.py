r"""Checkpoints of the learned samplers: weights plus a JSON model card.

A checkpoint called ``NAME`` (``best`` or ``last``) in a run folder is two files:

* ``NAME.safetensors`` when the ``safetensors`` package is installed, else ``NAME.pt``
  (a plain ``state_dict`` written with :func:`torch.save` and read back with
  ``torch.load(weights_only=True)``, which never unpickles code);
* ``NAME.json``, the model card::

    {
      "format": "rpo-model-card", "format_version": 1,
      "model": {"class": "GATCVAE", "variant": "joint_mask",
                "hparams": {"variant": "joint_mask", "n_arms": 1, "latent": 256, ...}},
      "skill": "pull_right", "arms": ["right"], "n_points": 100,
      "weights": "best.pt", "weights_sha256": "...", "parameters": 229775,
      "dataset": {"path": ..., "manifest_sha256": ..., "source_skill": ..., "reflected": false,
                  "samples": ..., "objects": ..., "n_points": 100, "mask_threshold": 0.006, ...},
      "training": {"lr": 0.001, "batch_size": 64, "seed": 0, "val_fraction": 0.1,
                   "loss_weights": {...}, "train_objects": [...], "val_objects": [...]},
      "epoch": 12, "metrics": {"train_total": ..., "val_total": ..., ...},
      "code_version": "0.1.0", "torch_version": "2.13.0+cpu", "created": "2025-...Z"
    }

:func:`load_checkpoint` rebuilds the model from the card and refuses, with an
:class:`~rpo_framework.errors.RpoError` naming the file, anything that does not match:
missing files, a different variant/skill/arms than expected, weights whose sha256, keys
or shapes disagree with the card.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from pathlib import Path
from typing import Any, Mapping

import torch

from ..datagen.format import sha256_of
from ..errors import RpoError
from .models import MODEL_CLASSES, PoseCVAE

CARD_FORMAT = "rpo-model-card"
CARD_FORMAT_VERSION = 1

try:  # optional dependency
    import safetensors.torch as _safetensors
except ImportError:  # pragma: no cover - depends on the environment
    _safetensors = None


def weights_suffix() -> str:
    """``.safetensors`` when the package is installed, else ``.pt``."""
    return ".safetensors" if _safetensors is not None else ".pt"


def _atomic_write_bytes(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    _atomic_write_bytes(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n"))


def card_path(path: str | Path, name: str = "best") -> Path:
    """The model card a path refers to: a run folder (its ``NAME.json``), a ``.json`` card,
    or a weights file (the card next to it)."""
    path = Path(path)
    if path.is_dir():
        return path / f"{name}.json"
    if path.suffix in (".pt", ".safetensors"):
        return path.with_suffix(".json")
    return path


def save_checkpoint(model: PoseCVAE, directory: str | Path, name: str = "best", *, skill: str,
                    arms: list[str], n_points: int, dataset: Mapping[str, Any] | None = None,
                    training: Mapping[str, Any] | None = None, epoch: int = 0,
                    metrics: Mapping[str, float] | None = None) -> Path:
    """Write ``NAME`` weights and model card into ``directory``; returns the card's path.

    Both files are written atomically (temporary name, then rename), the weights first;
    the card records the weights' sha256, so a torn pair is detected on load.
    """
    from .. import __version__

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    weights = directory / f"{name}{weights_suffix()}"
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    if _safetensors is not None:
        _atomic_write_bytes(weights, lambda tmp: _safetensors.save_file(state, str(tmp)))
    else:
        _atomic_write_bytes(weights, lambda tmp: torch.save(state, tmp))
    card = {
        "format": CARD_FORMAT,
        "format_version": CARD_FORMAT_VERSION,
        "model": {"class": type(model).__name__, "variant": model.variant, "hparams": model.hparams},
        "skill": skill,
        "arms": list(arms),
        "n_points": int(n_points),
        "weights": weights.name,
        "weights_sha256": sha256_of(weights),
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "dataset": dict(dataset or {}),
        "training": dict(training or {}),
        "epoch": int(epoch),
        "metrics": {k: float(v) for k, v in (metrics or {}).items()},
        "code_version": __version__,
        "torch_version": torch.__version__,
        "created": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    path = directory / f"{name}.json"
    _write_json(path, card)
    return path


def read_card(path: str | Path, name: str = "best") -> dict[str, Any]:
    """The model card of a checkpoint (see :func:`card_path`), checked for its format."""
    path = card_path(path, name)
    if not path.is_file():
        raise RpoError(f"checkpoint model card {path} does not exist")
    try:
        card = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RpoError(f"{path}: not a readable model card ({exc})") from None
    if not isinstance(card, dict) or card.get("format") != CARD_FORMAT:
        raise RpoError(f"{path}: not an rpo model card (format {card.get('format') if isinstance(card, dict) else None!r})")
    if int(card.get("format_version", 0)) > CARD_FORMAT_VERSION:
        raise RpoError(f"{path}: model card format {card.get('format_version')} is newer than this rpo "
                       f"understands ({CARD_FORMAT_VERSION})")
    for key in ("model", "skill", "arms", "weights"):
        if key not in card:
            raise RpoError(f"{path}: model card has no {key!r}")
    return card


def _read_weights(path: Path) -> dict[str, torch.Tensor]:
    if path.suffix == ".safetensors":
        if _safetensors is None:
            raise RpoError(f"{path}: reading .safetensors weights needs the 'safetensors' package")
        return _safetensors.load_file(str(path))
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt file or one holding more than tensors
        raise RpoError(f"{path}: cannot read weights ({exc})") from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise RpoError(f"{path}: not a state_dict of tensors")
    return state


def _summarise(names, limit: int = 6) -> str:
    names = sorted(names)
    more = f", ... ({len(names) - limit} more)" if len(names) > limit else ""
    return ", ".join(names[:limit]) + more


def load_checkpoint(path: str | Path, name: str = "best", *, expect_variant: str | None = None,
                    expect_skill: str | None = None, expect_arms: list[str] | tuple[str, ...] | None = None,
                    ) -> tuple[PoseCVAE, dict[str, Any]]:
    """Rebuild a model from its model card and weights; ``(model, card)``, model in eval mode.

    Args:
        path: run folder, model card or weights file (see :func:`card_path`).
        name: checkpoint name inside a run folder (``best`` or ``last``).
        expect_variant, expect_skill, expect_arms: when given, the card must match them.

    Raises:
        RpoError: missing files, unknown class, mismatching variant/skill/arms, or weights
            that do not match the card (sha256, missing/unexpected keys, shapes).
    """
    cpath = card_path(path, name)
    card = read_card(cpath)
    spec = card["model"]
    variant = spec.get("variant")
    if expect_variant is not None and variant != expect_variant:
        raise RpoError(f"{cpath}: a {variant!r} model, expected {expect_variant!r}")
    if expect_skill is not None and card["skill"] != expect_skill:
        raise RpoError(f"{cpath}: trained for skill {card['skill']!r}, not {expect_skill!r}")
    if expect_arms is not None and sorted(card["arms"]) != sorted(expect_arms):
        raise RpoError(f"{cpath}: trained for arms {card['arms']}, the skill uses {list(expect_arms)}")
    cls = MODEL_CLASSES.get(spec.get("class"))
    if cls is None:
        raise RpoError(f"{cpath}: unknown model class {spec.get('class')!r}; known: {sorted(MODEL_CLASSES)}")
    try:
        model = cls(**spec.get("hparams", {}))
    except (TypeError, ValueError) as exc:
        raise RpoError(f"{cpath}: the card's hyper-parameters do not build a {cls.__name__}: {exc}") from None
    if model.variant != variant:
        raise RpoError(f"{cpath}: card says variant {variant!r} but its hyper-parameters build {model.variant!r}")
    if len(card["arms"]) != model.n_arms:
        raise RpoError(f"{cpath}: {len(card['arms'])} arms in the card, n_arms={model.n_arms} in the model")
    wpath = cpath.parent / card["weights"]
    if not wpath.is_file():
        raise RpoError(f"checkpoint weights {wpath} (named by {cpath}) do not exist")
    if card.get("weights_sha256") and sha256_of(wpath) != card["weights_sha256"]:
        raise RpoError(f"{wpath}: sha256 does not match its model card {cpath} (weights replaced or torn write)")
    state = _read_weights(wpath)
    expected = model.state_dict()
    missing, unexpected = set(expected) - set(state), set(state) - set(expected)
    problems = []
    if missing:
        problems.append(f"missing keys: {_summarise(missing)}")
    if unexpected:
        problems.append(f"unexpected keys: {_summarise(unexpected)}")
    shapes = [f"{k}: weights {tuple(state[k].shape)}, model {tuple(v.shape)}"
              for k, v in expected.items() if k in state and state[k].shape != v.shape]
    if shapes:
        problems.append("shape mismatches: " + "; ".join(shapes[:6]) + (" ..." if len(shapes) > 6 else ""))
    if problems:
        raise RpoError(f"{wpath} does not match the {cls.__name__}({model.hparams_repr()}) of {cpath}", problems)
    model.load_state_dict(state, strict=True)
    model.eval()
    return model, card


def save_training_state(directory: str | Path, optimizer: torch.optim.Optimizer, state: Mapping[str, Any]) -> Path:
    """Optimizer state and loop bookkeeping for ``--resume`` (``last.state.pt``), readable
    with ``torch.load(weights_only=True)``: only tensors, numbers, strings, lists and dicts."""
    path = Path(directory) / "last.state.pt"
    _atomic_write_bytes(path, lambda tmp: torch.save({"optimizer": optimizer.state_dict(), **state}, tmp))
    return path


def load_training_state(directory: str | Path) -> dict[str, Any]:
    path = Path(directory) / "last.state.pt"
    if not path.is_file():
        raise RpoError(f"cannot resume: {path} does not exist")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise RpoError(f"cannot resume: {path} is not readable ({exc})") from None
