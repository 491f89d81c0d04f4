r"""Training of the learned samplers (``rpo train``).

One CVAE per skill, trained with Adam (learning rate :math:`10^{-3}`, paper appendix) on
a dataset folder of ``rpo datagen``. The samples are split by object
(:func:`~rpo_framework.learning.data.split_by_object`), so validation measures
generalisation to unseen objects. A run folder holds:

==========================  ==============================================================
``best.safetensors``        weights with the lowest validation loss, and ``best.json``
``last.safetensors``        weights after the latest epoch, and ``last.json``
``last.state.pt``           optimizer state, history and generator state for ``--resume``
``history.csv``             per-epoch loss terms (train and validation) and seconds
``loss.png``                the loss curves
==========================  ==============================================================

Training stops after ``epochs`` or when the validation loss has not improved for
``patience`` epochs. Validation uses the posterior mean (no sampling noise), so its loss
is deterministic.
"""

from __future__ import annotations

import csv
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from ..errors import RpoError
from .checkpoint import card_path, load_checkpoint, load_training_state, save_checkpoint, save_training_state
from .data import SkillDataset, mirror_skill, split_by_object, stack
from .losses import LossWeights, cvae_loss
from .models import MODEL_VARIANTS, PoseCVAE, build_model


@dataclass
class TrainResult:
    """What a training run produced."""

    out_dir: Path
    epochs_run: int  # epochs completed in total (including resumed ones)
    best_epoch: int
    best_loss: float  # validation loss at best_epoch (training loss without a validation split)
    stopped_early: bool
    history: list[dict[str, float]] = field(default_factory=list)

    @property
    def best_path(self) -> Path:
        return self.out_dir / "best.json"

    @property
    def last_path(self) -> Path:
        return self.out_dir / "last.json"


def available_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def resolve_dataset(skill: str, data_dir: str | Path | Sequence[str | Path]) -> SkillDataset:
    """The dataset of ``data_dir`` (one folder or several) for ``skill``: as is when
    recorded for ``skill``, mirrored when recorded for its mirror image (``pull_right``
    data for ``pull_left``)."""
    data = SkillDataset(data_dir, reflect=False)
    if data.source_skill == skill:
        return data
    if mirror_skill(data.source_skill) == skill:
        return SkillDataset(data_dir, reflect=True)
    raise RpoError(f"{data_dir}: a dataset of skill {data.source_skill!r}, cannot train {skill!r} from it "
                   f"(only the same skill or its mirror image {mirror_skill(data.source_skill)!r})")


def _run_epoch(model: PoseCVAE, tensors: Mapping[str, torch.Tensor], batch_size: int, weights: LossWeights,
               optimizer: torch.optim.Optimizer | None, generator: torch.Generator, on_batch=None) -> dict[str, float]:
    """One pass; trains when ``optimizer`` is given, else evaluates. Mean of each term."""
    n = tensors["x_bar"].size(0)
    order = torch.randperm(n, generator=generator) if optimizer is not None else torch.arange(n)
    sums: dict[str, float] = {}
    model.train(optimizer is not None)
    with torch.set_grad_enabled(optimizer is not None):
        for start in range(0, n, batch_size):
            idx = order[start:start + batch_size]
            b = {k: v[idx] for k, v in tensors.items()}
            out = model(b["x_bar"], b["T_o"], b["T_pc"], b["mask"] if model.has_mask else None, generator=generator)
            terms = cvae_loss(out, b, weights)
            if not torch.isfinite(terms["total"]):
                raise RpoError(f"training diverged: the loss is {terms['total'].item()} (try a lower learning rate)")
            if optimizer is not None:
                optimizer.zero_grad(set_to_none=True)
                terms["total"].backward()
                optimizer.step()
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach()) * len(idx)
            if on_batch is not None:
                on_batch(float(terms["total"].detach()))
    return {k: v / n for k, v in sums.items()}


def write_history(out_dir: Path, history: list[dict[str, float]], plot: bool = True) -> None:
    """``history.csv`` (and, when ``plot``, ``loss.png``) of the epochs so far."""
    if not history:
        return
    keys = list(dict.fromkeys(k for row in history for k in row))
    tmp = out_dir / ".history.csv.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for row in history:
            w.writerow({k: row.get(k, "") for k in keys})
    os.replace(tmp, out_dir / "history.csv")
    if plot:
        plot_history(out_dir / "loss.png", history)


def plot_history(path: Path, history: list[dict[str, float]]) -> None:
    """Loss curves (log scale): the total, and each term; solid train, dashed validation."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    keys = list(dict.fromkeys(k for row in history for k in row))
    epochs = [row["epoch"] for row in history]
    terms = [k[len("train_"):] for k in keys if k.startswith("train_") and k != "train_total"]
    fig = Figure(figsize=(11, 4))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    for split, style in (("train", "-"), ("val", "--")):
        if f"{split}_total" in keys:
            axes[0].plot(epochs, [row.get(f"{split}_total", math.nan) for row in history], style, label=split)
        for i, t in enumerate(terms):
            if f"{split}_{t}" in keys:
                axes[1].plot(epochs, [row.get(f"{split}_{t}", math.nan) for row in history], style, color=f"C{i}",
                             label=t if split == "train" else None)
    axes[0].set_title("total loss")
    axes[1].set_title("unweighted terms (solid: train, dashed: validation)")
    for ax in axes:
        ax.set_xlabel("epoch")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.13, top=0.92, wspace=0.18)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=100)
    os.replace(tmp, path)


#: The loss plot is redrawn at most this often during training (and always at the end).
PLOT_INTERVAL_S = 30.0


def train(skill: str, model_variant: str, data_dir: str | Path | Sequence[str | Path], out_dir: str | Path, epochs: int = 100,
          batch_size: int = 64, lr: float = 1e-3, val_fraction: float = 0.1, patience: int | None = 10,
          seed: int = 0, resume: bool = False, progress: bool = True, *,
          model_options: Mapping[str, Any] | None = None, loss_weights: Mapping[str, float] | None = None,
          num_threads: int | None = None, init_from: str | Path | None = None) -> TrainResult:
    """Train the ``model_variant`` CVAE of ``skill`` on ``data_dir`` into ``out_dir``.

    Args:
        skill: skill name; the dataset must be of this skill or of its mirror image.
        model_variant: ``joint_mask``, ``joint_trans``, ``indep_mask`` or ``pointnet``.
        data_dir: dataset folder of ``rpo datagen``, or a list of them (concatenated).
        out_dir: run folder (created); must not hold a run unless ``resume``.
        epochs: total epochs (a resumed run continues up to this number).
        batch_size, lr: mini-batch size and Adam learning rate.
        val_fraction: fraction of the *objects* held out for validation (0: none; best
            and early stopping then use the training loss).
        patience: stop after this many epochs without improvement (``None``/0: never).
        seed: seeds the initial weights, the split, the shuffling and the noise.
        resume: continue the run in ``out_dir`` from ``last`` (weights, optimizer state,
            history, generator state); the variant, hyper-parameters and dataset must match.
        progress: show a rich progress bar with the losses.
        model_options: hyper-parameters of the model class (e.g. ``{"hidden": 64}``).
        loss_weights: overrides of :class:`~rpo_framework.learning.losses.LossWeights`.
        num_threads: torch intra-op threads (default: the CPUs available to the process);
            the previous setting is restored afterwards.
        init_from: a checkpoint (run folder or model card) whose weights start a new run
            (fine-tuning, e.g. a pick-place model from a grasp-reorient one); it must be of
            the same variant, arm count and hyper-parameters. Not with ``resume``.
    """
    if model_variant not in MODEL_VARIANTS:
        raise RpoError(f"unknown model variant {model_variant!r}; known: {sorted(MODEL_VARIANTS)}")
    if epochs < 1 or batch_size < 1 or not lr > 0:
        raise RpoError(f"epochs and batch_size must be >= 1 and lr > 0 (got {epochs}, {batch_size}, {lr})")
    try:
        weights = LossWeights.from_dict(loss_weights)
    except ValueError as exc:
        raise RpoError(str(exc)) from None
    if resume and init_from is not None:
        raise RpoError("--init-from starts a new run; it cannot be combined with --resume")
    out_dir = Path(out_dir)
    data = resolve_dataset(skill, data_dir)
    train_set, val_set = split_by_object(data, val_fraction, seed)
    if len(train_set) == 0:
        raise RpoError(f"{data_dir}: no training samples after the validation split")
    train_t = stack(data, train_set.indices)
    val_t = stack(data, val_set.indices) if len(val_set) else None
    ids = data.object_ids
    training_info = {
        "lr": lr, "batch_size": batch_size, "seed": seed, "val_fraction": val_fraction, "patience": patience,
        "loss_weights": weights.as_dict(),
        "train_objects": sorted(int(i) for i in np.unique(ids[train_set.indices])),
        "val_objects": sorted(int(i) for i in np.unique(ids[val_set.indices])) if len(val_set) else [],
    }

    previous_threads = torch.get_num_threads()
    torch.set_num_threads(int(num_threads or available_cpus()))
    try:
        generator = torch.Generator().manual_seed(seed)
        if resume:
            model, card = _resume_model(out_dir, model_variant, skill, data, model_options, seed, val_fraction)
            optimizer = torch.optim.Adam(model.parameters(), lr=lr)
            state = load_training_state(out_dir)
            if int(state["epoch"]) != int(card["epoch"]):
                raise RpoError(f"cannot resume {out_dir}: last.json is from epoch {card['epoch']} but last.state.pt "
                               f"from epoch {state['epoch']} (interrupted while saving); start a new run")
            optimizer.load_state_dict(state["optimizer"])
            for group in optimizer.param_groups:
                group["lr"] = lr
            history: list[dict[str, float]] = [dict(r) for r in state["history"]]
            start_epoch = int(state["epoch"])
            best_loss, best_epoch = float(state["best_loss"]), int(state["best_epoch"])
            generator.set_state(state["generator"])
        else:
            if card_path(out_dir, "last").exists():
                raise RpoError(f"{out_dir} already holds a training run; resume it (--resume) or choose another --out")
            with torch.random.fork_rng(devices=[]):  # seeded initial weights, caller's RNG untouched
                torch.manual_seed(seed)
                try:
                    model = build_model(model_variant, n_arms=len(data.arms), **dict(model_options or {}))
                except (TypeError, ValueError) as exc:
                    raise RpoError(f"bad model options {dict(model_options or {})}: {exc}") from None
            if init_from is not None:
                training_info["init_from"] = _init_weights(model, init_from, list(data.arms))
            optimizer = torch.optim.Adam(model.parameters(), lr=lr)
            history, start_epoch, best_loss, best_epoch = [], 0, math.inf, 0
        out_dir.mkdir(parents=True, exist_ok=True)
        card_kw = dict(skill=skill, arms=data.arms, n_points=data.n_points, dataset=data.describe(),
                       training=training_info)
        stopped_early = bool(patience) and bool(history) and start_epoch - best_epoch >= patience
        bar = _ProgressBar(progress, epochs, math.ceil(len(train_set) / batch_size), model_variant, skill)
        last_plot = time.monotonic()
        with bar:
            bar.start(start_epoch)
            for epoch in range(start_epoch + 1, epochs + 1):
                if stopped_early:
                    break
                t0 = time.perf_counter()
                bar.new_epoch(epoch)
                tr = _run_epoch(model, train_t, batch_size, weights, optimizer, generator, bar.batch)
                row: dict[str, float] = {"epoch": epoch, **{f"train_{k}": v for k, v in tr.items()}}
                if val_t is not None:
                    va = _run_epoch(model, val_t, batch_size, weights, None, generator)
                    row.update({f"val_{k}": v for k, v in va.items()})
                row["seconds"] = time.perf_counter() - t0
                history.append(row)
                monitored = row["val_total"] if val_t is not None else row["train_total"]
                metrics = {k: v for k, v in row.items() if k not in ("epoch", "seconds")}
                if monitored < best_loss:
                    best_loss, best_epoch = monitored, epoch
                    save_checkpoint(model, out_dir, "best", epoch=epoch, metrics=metrics, **card_kw)
                save_checkpoint(model, out_dir, "last", epoch=epoch, metrics=metrics, **card_kw)
                save_training_state(out_dir, optimizer, {
                    "epoch": epoch, "history": history, "best_loss": best_loss, "best_epoch": best_epoch,
                    "generator": generator.get_state()})
                plot = time.monotonic() - last_plot > PLOT_INTERVAL_S
                write_history(out_dir, history, plot=plot)
                last_plot = time.monotonic() if plot else last_plot
                bar.end_epoch(row, best_epoch)
                if patience and epoch - best_epoch >= patience:
                    stopped_early = True
        write_history(out_dir, history, plot=True)
        epochs_run = int(history[-1]["epoch"]) if history else start_epoch
        return TrainResult(out_dir, epochs_run, best_epoch, best_loss, stopped_early, history)
    finally:
        torch.set_num_threads(previous_threads)


def _init_weights(model: PoseCVAE, source: str | Path, arms: list[str]) -> dict[str, Any]:
    """Copy the weights of the checkpoint ``source`` into ``model``; what the card records."""
    src, card = load_checkpoint(source)
    if src.variant != model.variant or src.hparams != model.hparams or list(card["arms"]) != arms:
        raise RpoError(f"--init-from {source}: a {card['model'].get('class')} {src.variant} model for arms "
                       f"{card['arms']} with {src.hparams}; this run builds {model.variant} for arms {arms} "
                       f"with {model.hparams}")
    model.load_state_dict(src.state_dict())
    return {"path": str(source), "skill": card.get("skill"), "epoch": card.get("epoch"),
            "weights_sha256": card.get("weights_sha256")}


def _resume_model(out_dir: Path, variant: str, skill: str, data: SkillDataset,
                  model_options: Mapping[str, Any] | None, seed: int,
                  val_fraction: float) -> tuple[PoseCVAE, dict[str, Any]]:
    model, card = load_checkpoint(out_dir, "last", expect_variant=variant, expect_skill=skill,
                                  expect_arms=data.arms)
    recorded_split = (card.get("training", {}).get("seed"), card.get("training", {}).get("val_fraction"))
    if recorded_split != (seed, val_fraction):
        raise RpoError(f"cannot resume {out_dir}: it was trained with seed {recorded_split[0]} and validation "
                       f"fraction {recorded_split[1]} (the object split); pass the same --seed")
    if model_options:
        wanted = build_model(variant, n_arms=len(data.arms), **dict(model_options)).hparams
        if wanted != model.hparams:
            raise RpoError(f"cannot resume {out_dir}: it was trained with {model.hparams}, asked for {wanted}")
    recorded = card.get("dataset", {}).get("manifest_sha256")
    if recorded and recorded != data.manifest_sha256:
        raise RpoError(f"cannot resume {out_dir}: it was trained on a different dataset (manifest sha256 "
                       f"{recorded[:12]}..., the data given has {data.manifest_sha256[:12]}...); start a new run")
    if bool(card.get("dataset", {}).get("reflected")) != data.reflected:
        raise RpoError(f"cannot resume {out_dir}: the run was trained with reflected={not data.reflected}")
    return model, card


class _ProgressBar:
    """A rich progress bar of epochs and batches with the latest losses (or nothing)."""

    def __init__(self, enabled: bool, epochs: int, batches: int, variant: str, skill: str):
        self.enabled, self.epochs, self.batches = enabled, epochs, batches
        self.title = f"{variant} {skill}"
        self.progress = None

    def __enter__(self) -> "_ProgressBar":
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

            from ..progress import progress

            self.progress = progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                     TimeElapsedColumn(), TextColumn("{task.fields[info]}"), transient=False, every_s=0)
            self.progress.__enter__()
            self.epoch_task = self.progress.add_task(self.title, total=self.epochs, info="")
            self.batch_task = self.progress.add_task("  batches", total=self.batches, info="", log=False)
        return self

    def __exit__(self, *exc) -> None:
        if self.progress is not None:
            self.progress.__exit__(*exc)

    def start(self, done: int) -> None:
        if self.progress is not None:
            self.progress.update(self.epoch_task, completed=done)

    def new_epoch(self, epoch: int) -> None:
        if self.progress is not None:
            self.progress.reset(self.batch_task, total=self.batches, description=f"  epoch {epoch}", info="")

    def batch(self, loss: float) -> None:
        if self.progress is not None:
            self.progress.update(self.batch_task, advance=1, info=f"loss {loss:.4g}")

    def end_epoch(self, row: Mapping[str, float], best_epoch: int) -> None:
        if self.progress is not None:
            parts = [f"train {row['train_total']:.4g}"]
            if "val_total" in row:
                parts.append(f"val {row['val_total']:.4g}")
            terms = ", ".join(f"{k[6:]} {v:.3g}" for k, v in row.items()
                              if k.startswith("train_") and k != "train_total")
            self.progress.update(self.epoch_task, advance=1,
                                 info=" | ".join(parts) + f" | best epoch {best_epoch} | {terms}")
