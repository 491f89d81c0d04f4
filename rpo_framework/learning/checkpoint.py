r"""Checkpoints of the learned samplers: weights plus a JSON model card.

A checkpoint called ``NAME`` (``best`` or ``last``) in a run folder is two files:

* ``NAME.safetensors``, the ``state_dict`` in the `safetensors` format (tensors and a
  JSON header, nothing executable). It is the only format written. Checkpoints of older
  versions may name ``NAME.pt`` weights instead (a plain ``state_dict`` written with
  :func:`torch.save`); those are still read, with ``torch.load(weights_only=True)``, which
  never unpickles code and refuses anything but tensors and plain containers;
* ``NAME.json``, the model card::

    {
      "format": "rpo-model-card", "format_version": 1,
      "model": {"class": "GATCVAE", "variant": "joint_mask",
                "hparams": {"variant": "joint_mask", "n_arms": 1, "latent": 256, ...}},
      "skill": "pull_right", "arms": ["right"], "n_points": 100,
      "weights": "best.safetensors", "weights_sha256": "...", "parameters": 229775,
      "dataset": {"path": ..., "manifest_sha256": ..., "source_skill": ..., "reflected": false,
                  "samples": ..., "objects": ..., "n_points": 100, "mask_threshold": 0.006, ...},
      "training": {"lr": 0.001, "batch_size": 64, "seed": 0, "val_fraction": 0.1,
                   "loss_weights": {...}, "train_objects": [...], "val_objects": [...]},
      "epoch": 12, "metrics": {"train_total": ..., "val_total": ..., ...},
      "code_version": "0.1.0", "torch_version": "2.13.0+cpu", "created": "2025-...Z"
    }

:func:`load_checkpoint` rebuilds the model from the card and refuses, with an
:class:`~rpo_framework.errors.RpoError` naming the file, anything that does not match or
cannot be read: a missing, unreadable or malformed card (not UTF-8, not JSON, fields of
the wrong type), missing or unreadable weights (a folder, truncated, corrupt, holding
pickled objects), a different variant/skill/arms than expected, weights whose sha256,
keys or shapes disagree with the card.

The training state ``last.state.pt`` (optimizer state and loop bookkeeping for
``--resume``) holds only tensors, numbers, strings, lists and dicts; it is written with
:func:`torch.save` and read with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any, Mapping

import safetensors.torch as _safetensors
import torch

from ..errors import RpoError
from .models import MODEL_CLASSES, PoseCVAE

CARD_FORMAT = "rpo-model-card"
CARD_FORMAT_VERSION = 1
WEIGHTS_SUFFIX = ".safetensors"
LEGACY_WEIGHTS_SUFFIX = ".pt"  # read, never written


def weights_suffix() -> str:
    """The suffix of the weights files :func:`save_checkpoint` writes (``.safetensors``)."""
    return WEIGHTS_SUFFIX


def _atomic_write_bytes(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    _atomic_write_bytes(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n",
                                                         encoding="utf-8"))


def card_path(path: str | Path, name: str = "best") -> Path:
    """The model card a path refers to: a run folder (its ``NAME.json``), a ``.json`` card,
    or a weights file (the card next to it)."""
    path = Path(path)
    if path.is_dir():
        return path / f"{name}.json"
    if path.suffix in (LEGACY_WEIGHTS_SUFFIX, WEIGHTS_SUFFIX):
        return path.with_suffix(".json")
    return path


def save_weights(state: Mapping[str, torch.Tensor], path: str | Path) -> str:
    """Write a ``state_dict`` as a ``.safetensors`` file, atomically; its sha256."""
    path = Path(path)
    if path.suffix != WEIGHTS_SUFFIX:
        raise ValueError(f"weights are written as {WEIGHTS_SUFFIX} files, not {path.name}")
    tensors = {k: v.detach().cpu().contiguous() for k, v in state.items()}
    data = _safetensors.save(tensors)
    _atomic_write_bytes(path, lambda tmp: tmp.write_bytes(data))
    return hashlib.sha256(data).hexdigest()


def save_checkpoint(model: PoseCVAE, directory: str | Path, name: str = "best", *, skill: str,
                    arms: list[str], n_points: int, dataset: Mapping[str, Any] | None = None,
                    training: Mapping[str, Any] | None = None, epoch: int = 0,
                    metrics: Mapping[str, float] | None = None) -> Path:
    """Write ``NAME.safetensors`` and the model card ``NAME.json`` into ``directory``;
    returns the card's path.

    Both files are written atomically (temporary name, then rename), the weights first;
    the card records the weights' sha256, so a torn pair is detected on load. A legacy
    ``NAME.pt`` left in the folder by an older version is removed once the new card names
    the new weights, so a run folder holds one weights file per checkpoint.
    """
    from .. import __version__

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    weights = directory / f"{name}{WEIGHTS_SUFFIX}"
    digest = save_weights(model.state_dict(), weights)
    card = {
        "format": CARD_FORMAT,
        "format_version": CARD_FORMAT_VERSION,
        "model": {"class": type(model).__name__, "variant": model.variant, "hparams": model.hparams},
        "skill": skill,
        "arms": list(arms),
        "n_points": int(n_points),
        "weights": weights.name,
        "weights_sha256": digest,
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
    stale = directory / f"{name}{LEGACY_WEIGHTS_SUFFIX}"
    if stale.is_file():
        stale.unlink()
    return path


def read_card(path: str | Path, name: str = "best") -> dict[str, Any]:
    """The model card of a checkpoint (see :func:`card_path`), checked for its format and
    the types of the fields :func:`load_checkpoint` uses."""
    return _read_card_file(card_path(path, name))


def _read_card_file(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise RpoError(f"checkpoint model card {path} does not exist")
    if not path.is_file():
        raise RpoError(f"checkpoint model card {path} is not a file")
    try:
        card = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise RpoError(f"{path}: cannot read the model card ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise RpoError(f"{path}: not a model card (not UTF-8 text: {exc.reason} at byte {exc.start})") from None
    except ValueError as exc:  # json.JSONDecodeError, and numbers too large to convert
        raise RpoError(f"{path}: not a model card (not valid JSON: {exc}); truncated or not written by rpo") from None
    if not isinstance(card, dict) or card.get("format") != CARD_FORMAT:
        raise RpoError(f"{path}: not an rpo model card (format {card.get('format') if isinstance(card, dict) else None!r})")
    version = card.get("format_version", 0)
    if not isinstance(version, int) or isinstance(version, bool):
        raise RpoError(f"{path}: model card format_version {version!r} is not an integer")
    if version > CARD_FORMAT_VERSION:
        raise RpoError(f"{path}: model card format {version} is newer than this rpo "
                       f"understands ({CARD_FORMAT_VERSION})")
    for key in ("model", "skill", "arms", "weights"):
        if key not in card:
            raise RpoError(f"{path}: model card has no {key!r}")
    model = card["model"]
    if not isinstance(model, dict) or not isinstance(model.get("hparams", {}), dict):
        raise RpoError(f"{path}: the card's 'model' must be a mapping with a mapping 'hparams'")
    if not isinstance(card["skill"], str):
        raise RpoError(f"{path}: the card's 'skill' must be a string, not {card['skill']!r}")
    if not isinstance(card["arms"], list) or not all(isinstance(a, str) for a in card["arms"]):
        raise RpoError(f"{path}: the card's 'arms' must be a list of arm names, not {card['arms']!r}")
    weights = card["weights"]
    if (not isinstance(weights, str) or not weights or Path(weights).name != weights
            or weights in (".", "..") or "\\" in weights):
        raise RpoError(f"{path}: the card's 'weights' must be a file name next to the card, not {weights!r}")
    if Path(weights).suffix not in (WEIGHTS_SUFFIX, LEGACY_WEIGHTS_SUFFIX):
        raise RpoError(f"{path}: weights {weights!r} are neither {WEIGHTS_SUFFIX} nor {LEGACY_WEIGHTS_SUFFIX}")
    digest = card.get("weights_sha256")
    if digest is not None and not (isinstance(digest, str) and len(digest) == 64
                                   and all(c in "0123456789abcdef" for c in digest)):
        raise RpoError(f"{path}: the card's weights_sha256 {digest!r} is not a sha256 hex digest")
    return card


def read_weights(path: str | Path, sha256: str | None = None, *, card: Path | None = None,
                 ) -> dict[str, torch.Tensor]:
    """The ``state_dict`` in a weights file: ``.safetensors``, or a legacy ``.pt`` read
    with ``torch.load(weights_only=True)``.

    The file is read once; when ``sha256`` is given, those bytes must have it. ``card``,
    the model card naming the file, only goes into the messages.

    Raises:
        RpoError: naming the file, when it is missing, not a file, unreadable, of another
            sha256, truncated or corrupt, or holding anything but a mapping name -> tensor.
    """
    path = Path(path)
    named_by = f" (named by {card})" if card is not None else ""
    if not path.exists():
        raise RpoError(f"checkpoint weights {path}{named_by} do not exist")
    if not path.is_file():
        raise RpoError(f"checkpoint weights {path}{named_by} are not a file")
    if path.suffix not in (WEIGHTS_SUFFIX, LEGACY_WEIGHTS_SUFFIX):
        raise RpoError(f"{path}: unknown weights format (expected {WEIGHTS_SUFFIX}, or legacy {LEGACY_WEIGHTS_SUFFIX})")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RpoError(f"{path}: cannot read weights ({exc.strerror or exc})") from None
    if sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:
        raise RpoError(f"{path}: sha256 does not match its model card{' ' + str(card) if card else ''} "
                       f"(weights replaced, corrupt or torn write)")
    try:
        if path.suffix == WEIGHTS_SUFFIX:
            state = _safetensors.load(data)
        else:
            state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated/corrupt file, or (.pt) one holding more than tensors
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RpoError(f"{path}: cannot read weights (truncated, corrupt or not a {path.suffix} "
                       f"state_dict: {detail[:300]})") from None
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in state.items()):
        raise RpoError(f"{path}: cannot read weights (not a state_dict of named tensors)")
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
        RpoError: naming the file: a missing or malformed card or weights file (see
            :func:`read_card` and :func:`read_weights`), unknown class, mismatching
            variant/skill/arms, or weights that do not match the card (sha256,
            missing/unexpected keys, shapes).
    """
    cpath = card_path(path, name)
    card = _read_card_file(cpath)  # resolved once: a card that is a folder is not a run folder
    spec = card["model"]
    variant = spec.get("variant")
    if expect_variant is not None and variant != expect_variant:
        raise RpoError(f"{cpath}: a {variant!r} model, expected {expect_variant!r}")
    if expect_skill is not None and card["skill"] != expect_skill:
        raise RpoError(f"{cpath}: trained for skill {card['skill']!r}, not {expect_skill!r}")
    if expect_arms is not None and sorted(card["arms"]) != sorted(expect_arms):
        raise RpoError(f"{cpath}: trained for arms {card['arms']}, the skill uses {list(expect_arms)}")
    cls = MODEL_CLASSES.get(spec.get("class")) if isinstance(spec.get("class"), str) else None
    if cls is None:
        raise RpoError(f"{cpath}: unknown model class {spec.get('class')!r}; known: {sorted(MODEL_CLASSES)}")
    try:
        model = cls(**spec.get("hparams", {}))
    except Exception as exc:  # whatever the constructor makes of values a card can hold
        raise RpoError(f"{cpath}: the card's hyper-parameters do not build a {cls.__name__}: "
                       f"{type(exc).__name__}: {exc}") from None
    if model.variant != variant:
        raise RpoError(f"{cpath}: card says variant {variant!r} but its hyper-parameters build {model.variant!r}")
    if len(card["arms"]) != model.n_arms:
        raise RpoError(f"{cpath}: {len(card['arms'])} arms in the card, n_arms={model.n_arms} in the model")
    wpath = cpath.parent / card["weights"]
    state = read_weights(wpath, card.get("weights_sha256"), card=cpath)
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
    dtypes = [f"{k}: weights {state[k].dtype}, model {v.dtype}" for k, v in expected.items()
              if k in state and (state[k].is_floating_point() != v.is_floating_point()
                                 or (not v.is_floating_point() and state[k].dtype != v.dtype))]
    if dtypes:  # floats of another precision convert; anything else (complex, ints for floats) does not
        problems.append("dtype mismatches: " + "; ".join(dtypes[:6]) + (" ..." if len(dtypes) > 6 else ""))
    if problems:
        raise RpoError(f"{wpath} does not match the {cls.__name__}({model.hparams_repr()}) of {cpath}", problems)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:  # keys and shapes are checked above; e.g. a dtype that does not convert
        raise RpoError(f"{wpath}: weights do not load into the {cls.__name__} of {cpath}: {exc}") from None
    model.eval()
    return model, card


def save_training_state(directory: str | Path, optimizer: torch.optim.Optimizer, state: Mapping[str, Any]) -> Path:
    """Optimizer state and loop bookkeeping for ``--resume`` (``last.state.pt``), readable
    with ``torch.load(weights_only=True)``: only tensors, numbers, strings, lists and dicts."""
    path = Path(directory) / "last.state.pt"
    _atomic_write_bytes(path, lambda tmp: torch.save({"optimizer": optimizer.state_dict(), **state}, tmp))
    return path


def load_training_state(directory: str | Path) -> dict[str, Any]:
    """What :func:`save_training_state` wrote, read with ``torch.load(weights_only=True)``."""
    path = Path(directory) / "last.state.pt"
    if not path.is_file():
        raise RpoError(f"cannot resume: {path} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated/corrupt, or holding more than plain data
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RpoError(f"cannot resume: {path} is not readable ({detail[:300]})") from None
    if not isinstance(state, dict) or not {"optimizer", "epoch"} <= set(state):
        raise RpoError(f"cannot resume: {path} is not an rpo training state (no optimizer state and epoch)")
    return state
