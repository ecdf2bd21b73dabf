"""The training loop: epochs of Adam steps, a validation pass after each, checkpoints.

:func:`fit` trains one model on any pair of datasets whose items are dicts with
``"input"`` (C, H, W) float32, ``"R"`` (3, 3) float32 canonical ``R_cam_obj``, optionally
``"t"`` (3,) float32 mm and ``"index"`` (int) — :class:`binpose.data.BinScanDataset`
yields exactly that. After every epoch it measures the symmetry-aware rotation error
(mean, median, mAA@5/10/20, degrees), the translation error (mm) and the validation loss
(the training loss on the validation set) and writes ``best.pt`` (the best epoch so far by
``FitSettings.select_by``: the lowest validation mean rotation error, or the lowest
validation loss as the rotation paper's code keeps), ``last.pt`` (resumable: optimiser,
epoch, RNG states), ``metrics.csv`` and ``curves.png``.

Resume: ``fit(..., resume=True)`` reloads ``last.pt`` and continues; the sampler order,
the augmentation and the worker seeds are functions of (seed, epoch) and the global RNG
states are restored, so the result equals an uninterrupted run bit for bit (same device,
same thread count).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict, cast

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from binpose.checkpoint import save_checkpoint, unwrap_model
from binpose.errors import BinposeError
from binpose.jsontypes import JsonDict
from binpose.metrics import summarize_rotation_errors, translation_error_mm
from binpose.rotations.losses import symmetric_loss_per_sample
from binpose.training.choices import SCHEDULES, SELECT_BY, SYMMETRY_LOSSES
from binpose.training.core import (
    ResumeState,
    StepSettings,
    autocast_context,
    eval_batches,
    resume_run,
    rotation_errors_deg,
    train_epoch_core,
)
from binpose.training.distributed import DistInfo, all_gather_objects, barrier
from binpose.training.metrics_log import plot_curves, write_metrics_csv
from binpose.training.rng import capture_rng_state, restore_rng_state
from binpose.training.schedule import learning_rate

if TYPE_CHECKING:
    from binpose.data.spec import InputSpec
    from binpose.model.network import PoseNet
    from binpose.rotations.configs import RotationConfig
    from binpose.symmetry import SymmetryGroup

    class _CheckpointCommon(TypedDict):
        """The :func:`save_checkpoint` arguments every checkpoint of a run shares."""

        config: RotationConfig
        input_spec: InputSpec
        symmetry: SymmetryGroup
        meta: JsonDict


__all__ = [
    "SCHEDULES",
    "SELECT_BY",
    "SYMMETRY_LOSSES",
    "FitResult",
    "FitSettings",
    "autocast_context",
    "fit",
    "rotation_loss",
    "rotation_loss_per_sample",
    "step_settings",
    "train_epoch",
    "validate",
]


BEST_NAME = "best.pt"
LAST_NAME = "last.pt"
PLOT_EVERY_S = 30.0
"""``curves.png`` is redrawn after an epoch when this many seconds passed since the last."""
SELECT_KEYS = {"error": "mean", "loss": "loss"}
"""The key of :func:`validate`'s result that each ``FitSettings.select_by`` minimises."""


@dataclass
class FitSettings:
    """How to train (resolved values; the CLI resolves ``auto`` choices before).

    Attributes:
        epochs: total number of epochs (a resumed run continues up to it).
        batch_size: samples per step and process.
        lr: Adam learning rate (the paper: 1e-3).
        workers: DataLoader worker processes (0 = load in the training process).
        device: ``"cpu"`` or ``"cuda"`` / ``"cuda:N"``.
        precision: ``"fp32"`` or ``"bf16"`` (autocast for the forward pass).
        channels_last: use the channels-last memory format (faster convolutions on some
            CPUs/GPUs).
        seed: the run's seed (sampler order, augmentation, worker seeds).
        translation_weight: weight of the translation L1 loss (normalised units).
        progress: show a tqdm progress bar (main process only).
        schedule: ``"constant"`` (the paper: ``lr`` throughout) or ``"cosine"`` (linear
            warm-up over ``warmup_epochs``, then a cosine decay towards ``lr *
            min_lr_ratio``, reached one step after the last). The rate is a function of the
            step index and of ``lr``, ``epochs``, ``warmup_epochs`` and the steps per epoch,
            so a resumed run with the same settings follows the same schedule (another
            rate, schedule, warm-up or batch size is refused; another ``epochs`` is allowed
            and noted: the schedule is recomputed for the new length).
        warmup_epochs: length of the linear warm-up (``"cosine"`` only), in epochs.
        min_lr_ratio: the final learning rate as a share of ``lr`` (``"cosine"`` only).
        symmetry_loss: ``"canonical"`` (the bin paper: the loss against the canonical
            label) or ``"min"`` (the loss minimised over the symmetry group: each sample's
            loss is the smallest over the targets ``R @ S_k``).
        select_by: what picks ``best.pt``: ``"error"`` (the lowest validation mean rotation
            error, binpose's) or ``"loss"`` (the lowest validation loss, i.e. the training
            loss computed on the validation set: the rotation paper's code). A strictly
            lower value makes a new best; a resumed run must keep the criterion.
    """

    epochs: int = 200
    batch_size: int = 16
    lr: float = 1e-3
    workers: int = 0
    device: str = "cpu"
    precision: str = "fp32"
    channels_last: bool = False
    seed: int = 0
    translation_weight: float = 1.0
    progress: bool = True
    schedule: str = "constant"
    warmup_epochs: float = 1.0
    min_lr_ratio: float = 0.01
    symmetry_loss: str = "canonical"
    select_by: str = "error"

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if not (self.lr > 0):
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.workers < 0:
            raise ValueError(f"workers must be >= 0, got {self.workers}")
        if self.precision not in ("fp32", "bf16"):
            raise ValueError(f"precision must be 'fp32' or 'bf16', got {self.precision!r}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if not (self.warmup_epochs >= 0 and math.isfinite(self.warmup_epochs)):
            raise ValueError(f"warmup_epochs must be >= 0, got {self.warmup_epochs}")
        if not 0.0 <= self.min_lr_ratio <= 1.0:
            raise ValueError(f"min_lr_ratio must be in [0, 1], got {self.min_lr_ratio}")
        if self.symmetry_loss not in SYMMETRY_LOSSES:
            raise ValueError(
                f"symmetry_loss must be one of {SYMMETRY_LOSSES}, got {self.symmetry_loss!r}"
            )
        if self.select_by not in SELECT_BY:
            raise ValueError(f"select_by must be one of {SELECT_BY}, got {self.select_by!r}")

    def lr_at(self, step: int, steps_per_epoch: int) -> float:
        """The learning rate of optimisation step ``step`` (0-based, over the whole run;
        :func:`binpose.training.schedule.learning_rate` of these settings).

        Args:
            step: global step index, ``(epoch - 1) * steps_per_epoch + step_in_epoch``.
            steps_per_epoch: optimiser steps in one epoch (>= 1).
        """
        return learning_rate(
            step,
            steps_per_epoch,
            lr=self.lr,
            schedule=self.schedule,
            epochs=self.epochs,
            warmup_epochs=self.warmup_epochs,
            min_lr_ratio=self.min_lr_ratio,
        )


@dataclass
class FitResult:
    """What one training run produced (errors in degrees / mm)."""

    out_dir: Path
    best_epoch: int
    best: JsonDict
    last: JsonDict
    history: list[JsonDict]
    epochs_run: int
    resumed_from: int | None = None
    seconds: float = 0.0
    extra: JsonDict = field(default_factory=dict)

    @property
    def best_path(self) -> Path:
        return self.out_dir / BEST_NAME

    @property
    def last_path(self) -> Path:
        return self.out_dir / LAST_NAME


def _set_epoch(ds: object, epoch: int) -> None:
    """Tell a dataset (or the dataset inside a Subset) which epoch it is (augmentation)."""
    target = ds
    while target is not None:
        fn = getattr(target, "set_epoch", None)
        if callable(fn):
            fn(epoch)
            return
        target = getattr(target, "dataset", None)


def _loader(
    ds: Dataset, settings: FitSettings, dist: DistInfo, *, shuffle: bool, drop_last_one: bool
) -> tuple[DataLoader, DistributedSampler]:
    sampler: DistributedSampler = DistributedSampler(
        ds,
        num_replicas=dist.world_size,
        rank=dist.rank,
        shuffle=shuffle,
        seed=settings.seed,
        drop_last=False,
    )
    per_rank = len(sampler)
    # BatchNorm cannot normalise a batch of one sample after the 1x1 global pool of the
    # full trunk at tiny sizes; a final batch of exactly one is dropped in training.
    drop_last = (
        drop_last_one and per_rank > settings.batch_size and (per_rank % settings.batch_size == 1)
    )
    cuda = torch.device(settings.device).type == "cuda"
    loader = DataLoader(
        ds,
        batch_size=settings.batch_size,
        sampler=sampler,
        num_workers=settings.workers,
        pin_memory=cuda,
        drop_last=drop_last,
        generator=torch.Generator(),
    )
    return loader, sampler


def validate(
    model: torch.nn.Module,
    loader: DataLoader,
    config: RotationConfig,
    symmetry: SymmetryGroup,
    settings: FitSettings,
    dist: DistInfo | None = None,
) -> dict[str, Any]:
    """Validation metrics of ``model`` over ``loader`` (all ranks' shards combined).

    Returns:
        ``{"n", "mean", "median", "maa5", "maa10", "maa20"}`` (degrees / fractions,
        symmetry-aware), ``"loss"`` (the mean over the samples of the training loss,
        :func:`sample_losses`) and ``"t_mean_mm"``, ``"t_median_mm"`` (None without a
        translation head or label); ``"rot_errors"`` / ``"t_errors"`` per sample (index
        order).
    """

    dist = dist or DistInfo()
    net = cast("PoseNet", unwrap_model(model))
    idx_l, rot_l, t_l, loss_l = [], [], [], []
    for b, out in eval_batches(net, loader, step_settings(settings)):
        # decoded under the forward pass's autocast, as the bin trainer always validated
        # (the shipped model's best epoch was chosen so); the cube benchmark decodes in fp32
        with autocast_context(settings.device, settings.precision):
            rot_l.append(rotation_errors_deg(config, out["rotation"], b["R"], symmetry))
        # the loss in float32 outside autocast, as train_epoch computes it
        loss_l.append(sample_losses(net, config, out, b, symmetry, settings).double().cpu())
        if "translation" in out and "t" in b:
            te = translation_error_mm(out["translation"].double().cpu(), b["t"].double().cpu())
            t_l.append(np.asarray(te, dtype=np.float64))
        if "index" in b:
            idx_l.append(np.asarray(torch.as_tensor(b["index"]).cpu(), dtype=np.int64))
        else:
            idx_l.append(np.full(len(rot_l[-1]), -1, dtype=np.int64))
    local = (
        np.concatenate(idx_l) if idx_l else np.zeros(0, np.int64),
        np.concatenate(rot_l) if rot_l else np.zeros(0),
        np.concatenate(t_l) if t_l else None,
        np.concatenate([x.numpy() for x in loss_l]) if loss_l else np.zeros(0),
    )
    parts = all_gather_objects(dist, local)
    idx = np.concatenate([p[0] for p in parts])
    rot = np.concatenate([p[1] for p in parts])
    t_err = None if any(p[2] is None for p in parts) else np.concatenate([p[2] for p in parts])
    losses = np.concatenate([p[3] for p in parts])
    if dist.enabled and (idx >= 0).all():  # the sampler pads shards with repeats: dedupe
        idx, first = np.unique(idx, return_index=True)
        rot = rot[first]
        losses = losses[first]
        t_err = None if t_err is None else t_err[first]
    if rot.size == 0:
        raise BinposeError("the validation set is empty: nothing to select the best epoch by")
    summary = {k: float(v) for k, v in summarize_rotation_errors(rot).items()}
    result: dict[str, Any] = {"n": int(rot.size), **summary}
    result["loss"] = float(np.mean(losses))
    result["t_mean_mm"] = None if t_err is None else float(np.mean(t_err))
    result["t_median_mm"] = None if t_err is None else float(np.median(t_err))
    result["rot_errors"] = rot
    result["t_errors"] = t_err
    return result


def _public(val: dict[str, Any]) -> JsonDict:
    return {k: v for k, v in val.items() if k not in ("rot_errors", "t_errors")}


def _resume_changes(
    stored: JsonDict,
    config: RotationConfig,
    net: PoseNet,
    input_spec: InputSpec,
    meta: JsonDict,
    settings: FitSettings,
) -> list[str]:
    """What changed since the run in ``stored`` (a ``last.pt``'s dict): its model, data,
    optimisation or selection settings; [] when it may be resumed."""
    problems = []
    if stored["config"]["name"] != config.name:
        problems.append(f"rotation config {stored['config']['name']!r} != {config.name!r}")
    # runs written before these settings existed decoded softly and selected by the error
    old_decode = stored["config"].get("bin_decode", "soft")
    new_decode = getattr(config, "bin_decode", "soft")
    if old_decode != new_decode:
        problems.append(f"bin_decode was {old_decode!r}, now {new_decode!r}")
    old_select = (stored.get("metrics") or {}).get("select_by", "error")
    if old_select != settings.select_by:
        problems.append(f"select_by was {old_select!r}, now {settings.select_by!r}")
    if stored["model_kwargs"] != net.model_kwargs:
        problems.append(f"model {stored['model_kwargs']} != {net.model_kwargs}")
    if stored["input_spec"] != input_spec.to_dict():
        problems.append("input spec (size, channels or normalisation) differs")
    fp_old = stored["meta"].get("data_fingerprint")
    fp_new = meta.get("data_fingerprint")
    if fp_old is not None and fp_new is not None and fp_old != fp_new:
        problems.append(f"training data changed (fingerprint {fp_old} != {fp_new})")
    old_args, new_args = stored["meta"].get("args") or {}, meta.get("args") or {}
    for key in ("lr", "schedule", "warmup_epochs", "batch_size", "symmetry_loss"):
        if key in old_args and key in new_args and old_args[key] != new_args[key]:
            problems.append(f"{key} was {old_args[key]!r}, now {new_args[key]!r}")
    if stored.get("rng_state") is None:
        problems.append("it holds no RNG state (not a last.pt)")
    return problems


def rotation_loss_per_sample(
    config: RotationConfig,
    raw: torch.Tensor,
    R: torch.Tensor,
    symmetry: SymmetryGroup,
    settings: FitSettings,
) -> torch.Tensor:
    """Each sample's rotation loss under ``settings.symmetry_loss``
    (:func:`binpose.rotations.losses.symmetric_loss_per_sample`); (B,)."""
    return symmetric_loss_per_sample(config, raw, R, symmetry, settings.symmetry_loss)


def rotation_loss(
    config: RotationConfig,
    raw: torch.Tensor,
    R: torch.Tensor,
    symmetry: SymmetryGroup,
    settings: FitSettings,
) -> torch.Tensor:
    """The batch mean of :func:`rotation_loss_per_sample` (same arguments); a scalar."""
    return rotation_loss_per_sample(config, raw, R, symmetry, settings).mean()


def sample_losses(
    net: PoseNet,
    config: RotationConfig,
    out: dict[str, torch.Tensor],
    b: dict[str, Any],
    symmetry: SymmetryGroup,
    settings: FitSettings,
) -> torch.Tensor:
    """Each sample's training loss (what :func:`train_epoch` minimises, per sample).

    The rotation loss (:func:`rotation_loss_per_sample`) plus, with a translation head and
    label, ``translation_weight`` times the mean absolute error of the normalised
    translation over x, y, z; the batch mean of this is the training loss.

    Args:
        net: the PoseNet (its ``translation_mm_to_normalized``).
        config: the ``RotationConfig``.
        out: the model's outputs, ``"rotation"`` (B, dim) [, ``"translation"`` (B, 3) mm].
        b: the batch, ``"R"`` (B, 3, 3) [, ``"t"`` (B, 3) mm].
        symmetry: the ``SymmetryGroup``.
        settings: ``symmetry_loss`` and ``translation_weight``.

    Returns:
        (B,) float32 losses.
    """
    loss = rotation_loss_per_sample(
        config, out["rotation"].float(), b["R"].float(), symmetry, settings
    )
    if "translation" in out and "t" in b:
        t_err = net.translation_mm_to_normalized(
            out["translation"].float()
        ) - net.translation_mm_to_normalized(b["t"].float())
        loss = loss + settings.translation_weight * t_err.abs().mean(dim=-1)
    return loss


def step_settings(settings: FitSettings) -> StepSettings:
    """The step settings of a bin run (its NaN policy: stop with a hint)."""
    return StepSettings(
        device=settings.device,
        precision=settings.precision,
        channels_last=settings.channels_last,
        nan_policy="raise",
    )


def train_epoch(
    model: torch.nn.Module,
    loader: DataLoader,
    optimizer: torch.optim.Optimizer,
    config: RotationConfig,
    symmetry: SymmetryGroup,
    settings: FitSettings,
    *,
    desc: str = "",
    progress: bool = False,
    max_steps: int | None = None,
    first_step: int = 0,
) -> dict[str, float]:
    """One pass of Adam steps over ``loader`` (:func:`binpose.training.core.train_epoch_core`).

    The rotation loss is :func:`rotation_loss` on the float32 head output; with a
    translation head, plus ``translation_weight`` times the L1 loss on the normalised
    translation (the bin paper's). Losses and raw outputs are kept on the device and read
    once at the end (no per-step synchronisation on a GPU).

    Args:
        model: the PoseNet, or its DistributedDataParallel wrapper.
        loader: batches of ``{"input" (B, C, H, W), "R" (B, 3, 3), "t" (B, 3) mm}``.
        optimizer: the optimiser over the model's parameters.
        config: the ``RotationConfig``.
        symmetry: ``SymmetryGroup`` for the training rotation error.
        settings: device, precision, channels_last, translation_weight.
        desc: progress-bar label.
        progress: show a tqdm bar with the running loss.
        max_steps: stop after this many steps (benchmarks).
        first_step: global index of this epoch's first step (the learning-rate schedule,
            :meth:`FitSettings.lr_at`).

    Returns:
        Sums over the samples: ``loss``, ``rot`` (rotation loss), ``t`` (translation loss),
        ``err`` (training rotation error, degrees, symmetry-aware) and ``n`` (samples).

    Raises:
        BinposeError: when the loss is not finite.
    """
    net = cast("PoseNet", unwrap_model(model))
    has_t = net.has_translation
    steps_per_epoch = max(1, len(loader) if max_steps is None else min(len(loader), max_steps))

    def loss_fn(
        out: dict[str, torch.Tensor], b: dict[str, Any]
    ) -> tuple[torch.Tensor, dict[str, Any]]:
        loss_rot = rotation_loss(
            config, out["rotation"].float(), b["R"].float(), symmetry, settings
        )
        if not has_t:
            return loss_rot, {"rot": loss_rot}
        loss_t = torch.nn.functional.l1_loss(
            net.translation_mm_to_normalized(out["translation"]),
            net.translation_mm_to_normalized(b["t"].float()),
        )
        return loss_rot + settings.translation_weight * loss_t, {"rot": loss_rot, "t": loss_t}

    sums = train_epoch_core(
        model,
        loader,
        optimizer,
        loss_fn,
        step_settings(settings),
        config=config,
        symmetry=symmetry,
        lr_at=lambda k: settings.lr_at(first_step + k, steps_per_epoch),
        max_steps=max_steps,
        desc=desc,
        progress=progress,
    )
    return {
        "loss": sums.loss,
        "rot": sums.parts.get("rot", 0.0),
        "t": sums.parts.get("t", 0.0),
        "err": float(sums.rot_errors_deg.sum()),
        "n": sums.n,
    }


@dataclass
class _RunState:
    """Where a run stands: its history and best epoch so far, and the state it resumed
    from (None for a fresh run)."""

    history: list[JsonDict] = field(default_factory=list)
    best_epoch: int = 0
    best_val: JsonDict | None = None
    resumed: ResumeState | None = None

    @classmethod
    def resuming(cls, resumed: ResumeState | None) -> _RunState:
        if resumed is None:
            return cls()
        return cls(resumed.history, resumed.best_epoch, resumed.best_val, resumed)

    @property
    def start_epoch(self) -> int:
        """Epochs completed before this call (0 for a fresh run)."""
        return 0 if self.resumed is None else self.resumed.epoch

    @property
    def resumed_from(self) -> int | None:
        return None if self.resumed is None else self.resumed.epoch


def _resume(
    last_path: Path,
    net: PoseNet,
    config: RotationConfig,
    input_spec: InputSpec,
    meta: JsonDict,
    settings: FitSettings,
    say: Callable[[str], None],
    name: str,
) -> ResumeState | None:
    """Load ``last.pt`` into ``net`` and return its resume state; None without one
    (:func:`binpose.training.core.resume_run`, refusing a run whose settings changed)."""
    resumed = resume_run(
        last_path,
        lambda stored: _resume_changes(stored, config, net, input_spec, meta, settings),
    )
    if resumed is None:
        say(f"{name}: no {last_path} to resume from; starting at epoch 1")
        return None
    old_epochs = ((resumed.payload.get("meta") or {}).get("args") or {}).get("epochs")
    if settings.schedule == "cosine" and old_epochs not in (None, settings.epochs):
        say(
            f"{name}: note: the run was planned for {old_epochs} epochs, now "
            f"{settings.epochs}: the cosine schedule is recomputed for the new length "
            "(the learning rate jumps to where the longer schedule is)"
        )
    net.load_state_dict(resumed.weights)
    say(f"{name}: resuming from {last_path} after epoch {resumed.state.epoch}")
    return resumed.state


def _improves(val: dict[str, Any], best_val: JsonDict | None, select_by: str) -> bool:
    """Whether ``val`` beats the best so far by ``select_by`` (strictly lower; the first
    epoch always, and an old best without the criterion's key)."""
    key = SELECT_KEYS[select_by]
    if best_val is None or best_val.get(key) is None:
        return True
    return bool(val[key] < best_val[key])


def _epoch_row(
    epoch: int,
    tot: dict[str, float],
    val: dict[str, Any],
    *,
    has_t: bool,
    lr: float,
    seconds: float,
    train_seconds: float,
    is_best: bool,
) -> JsonDict:
    """One row of ``metrics.csv`` (means over the samples; degrees, mm, seconds)."""
    nn_ = max(tot["n"], 1)
    return {
        "epoch": epoch,
        "train_loss": tot["loss"] / nn_,
        "train_rot_loss": tot["rot"] / nn_,
        "train_t_loss": tot["t"] / nn_ if has_t else None,
        "train_rot_mean_deg": tot["err"] / nn_,
        "val_loss": val["loss"],
        "val_rot_mean_deg": val["mean"],
        "val_rot_median_deg": val["median"],
        "val_maa5": val["maa5"],
        "val_maa10": val["maa10"],
        "val_maa20": val["maa20"],
        "val_t_mean_mm": val["t_mean_mm"],
        "val_t_median_mm": val["t_median_mm"],
        "lr": lr,
        "seconds": seconds,
        "train_images_per_s": tot["n"] / train_seconds if train_seconds > 0 else None,
        "train_samples": int(tot["n"]),
        "best": bool(is_best),
    }


def _epoch_log(name: str, epochs: int, row: JsonDict, val: dict[str, Any]) -> str:
    """The log line of one epoch."""
    t_txt = "" if val["t_mean_mm"] is None else f"  t {val['t_mean_mm']:.1f} mm"
    return (
        f"{name} epoch {row['epoch']}/{epochs}  loss {row['train_loss']:.4f}  "
        f"train {row['train_rot_mean_deg']:.2f}°  val loss {val['loss']:.4f}  "
        f"val mean {val['mean']:.2f}° "
        f"median {val['median']:.2f}°  mAA@5/10/20 {val['maa5']:.2f}/"
        f"{val['maa10']:.2f}/{val['maa20']:.2f}{t_txt}  {row['seconds']:.1f} s"
        + ("  *best" if row["best"] else "")
    )


def _save_epoch(
    out_dir: Path,
    net: PoseNet,
    optimizer: torch.optim.Optimizer,
    state: _RunState,
    epoch: int,
    val: dict[str, Any],
    common: _CheckpointCommon,
    select_by: str,
) -> None:
    """``best.pt`` (when this epoch is the best), the resumable ``last.pt``, metrics.csv.

    Both checkpoints' ``metrics`` hold ``select_by``, the criterion of ``best_epoch``."""
    resume = ResumeState(
        epoch=epoch,
        history=state.history,
        optimizer_state=optimizer.state_dict(),
        rng_state=capture_rng_state(),
        best_epoch=state.best_epoch,
        best_val=state.best_val,
    )
    metrics = {**resume.metrics(), "val": _public(val), "select_by": select_by}
    if state.best_epoch == epoch:
        save_checkpoint(out_dir / BEST_NAME, net, metrics=metrics, epoch=epoch, **common)
    save_checkpoint(
        out_dir / LAST_NAME,
        net,
        metrics=metrics,
        optimizer=optimizer,
        epoch=epoch,
        rng_state=resume.rng_state,
        **common,
    )
    write_metrics_csv(out_dir / "metrics.csv", state.history)


def _maybe_plot(
    out_dir: Path, history: list[JsonDict], name: str, last_plot: float, *, force: bool
) -> float:
    """Redraw ``curves.png`` (about 0.2 s) at most every PLOT_EVERY_S, and when ``force``;
    returns the time of the last drawing."""
    if force or time.perf_counter() - last_plot > PLOT_EVERY_S:
        plot_curves(out_dir / "curves.png", history, title=name)
        return time.perf_counter()
    return last_plot


def _optimisation(
    net: torch.nn.Module, settings: FitSettings, dist: DistInfo, state: _RunState
) -> tuple[torch.nn.Module, torch.optim.Optimizer]:
    """The model to step (DDP-wrapped when distributed) and its Adam, with a resumed run's
    optimiser and RNG states restored."""
    from torch.nn.parallel import DistributedDataParallel

    train_model: torch.nn.Module = net
    if dist.enabled:
        dev = torch.device(settings.device)
        ids = [dev.index or 0] if dev.type == "cuda" else None
        train_model = DistributedDataParallel(net, device_ids=ids)
    optimizer = torch.optim.Adam(net.parameters(), lr=settings.lr)
    if state.resumed is not None:
        optimizer.load_state_dict(state.resumed.optimizer_state)
        restore_rng_state(state.resumed.rng_state)
    return train_model, optimizer


def _check_datasets(train_ds: Dataset, val_ds: Dataset) -> None:
    if len(train_ds) == 0:  # type: ignore[arg-type]
        raise BinposeError("the training set is empty")
    if len(val_ds) == 0:  # type: ignore[arg-type]
        raise BinposeError("the validation set is empty: nothing to select the best epoch by")


def _train_summed(
    loop: tuple[torch.nn.Module, DataLoader, torch.optim.Optimizer],
    config: RotationConfig,
    symmetry: SymmetryGroup,
    settings: FitSettings,
    dist: DistInfo,
    epoch: int,
    name: str,
) -> dict[str, float]:
    """One epoch of :func:`train_epoch` on ``loop`` (model, loader, optimiser), its sums
    added over every process of a distributed run."""
    train_model, train_loader, optimizer = loop
    sums = train_epoch(
        train_model,
        train_loader,
        optimizer,
        config,
        symmetry,
        settings,
        desc=f"{name} epoch {epoch}/{settings.epochs}".strip(),
        progress=settings.progress and dist.is_main,
        first_step=(epoch - 1) * len(train_loader),
    )
    return {k: sum(s[k] for s in all_gather_objects(dist, sums)) for k in sums}


def _prepare_net(model: torch.nn.Module, settings: FitSettings) -> PoseNet:
    """The bare network (DDP unwrapped) on the run's device, channels-last if asked."""
    net = cast("PoseNet", unwrap_model(model)).to(settings.device)
    if settings.channels_last:
        net = net.to(memory_format=torch.channels_last)
    return net


def _checkpoint_common(
    config: RotationConfig, input_spec: InputSpec, symmetry: SymmetryGroup, meta: JsonDict
) -> _CheckpointCommon:
    """The :func:`save_checkpoint` arguments every checkpoint of a run shares."""
    return {"config": config, "input_spec": input_spec, "symmetry": symmetry, "meta": meta}


def _order_epoch(
    loader: DataLoader, sampler: DistributedSampler, dataset: Dataset, seed: int, epoch: int
) -> None:
    """Set the shuffling and the augmentation of ``epoch`` from the run's seed, so that a
    resumed run draws what the uninterrupted one would have."""
    sampler.set_epoch(epoch)
    assert loader.generator is not None
    loader.generator.manual_seed(seed * 1_000_003 + epoch)
    _set_epoch(dataset, epoch)


def fit(
    model: torch.nn.Module,
    config: RotationConfig,
    train_ds: Dataset,
    val_ds: Dataset,
    out_dir: str | Path,
    settings: FitSettings,
    *,
    input_spec: InputSpec,
    symmetry: SymmetryGroup,
    meta: JsonDict,
    dist: DistInfo | None = None,
    resume: bool = False,
    log: Callable[[str], None] = print,
    name: str = "",
) -> FitResult:
    """Train ``model`` with ``config``'s loss; validate, checkpoint and log every epoch.

    Args:
        model: a PoseNet from :func:`binpose.model.build_model` (on the CPU; moved here).
        config: the ``RotationConfig`` (its ``loss`` and ``representation.decode``).
        train_ds: training dataset (augmenting; ``set_epoch(epoch)`` is called if present).
        val_ds: validation dataset (no augmentation).
        out_dir: run folder: ``best.pt``, ``last.pt``, ``metrics.csv``, ``curves.png``.
        settings: :class:`FitSettings`.
        input_spec: the ``InputSpec`` the datasets use (stored in checkpoints).
        symmetry: the ``SymmetryGroup`` for the errors (stored in checkpoints).
        meta: JSON-able run description stored in checkpoints (args, data fingerprint ...).
        dist: the DDP process info (only rank 0 writes files).
        resume: continue from ``out_dir/last.pt`` when it exists.
        log: where epoch summaries go (rank 0 only).
        name: label for the progress bar and log lines.

    Returns:
        :class:`FitResult` (best epoch and metrics, history).

    Raises:
        BinposeError: an unusable resume checkpoint, an empty dataset, or a NaN loss.
    """
    dist = dist or DistInfo()
    out_dir = Path(out_dir)
    t_start = time.perf_counter()
    _check_datasets(train_ds, val_ds)
    net = _prepare_net(model, settings)
    say = log if dist.is_main else (lambda _msg: None)
    last_path = out_dir / LAST_NAME
    state = _RunState.resuming(
        _resume(last_path, net, config, input_spec, meta, settings, say, name) if resume else None
    )
    train_model, optimizer = _optimisation(net, settings, dist, state)

    train_loader, train_sampler = _loader(
        train_ds, settings, dist, shuffle=True, drop_last_one=True
    )
    val_loader, _ = _loader(val_ds, settings, dist, shuffle=False, drop_last_one=False)
    common = _checkpoint_common(config, input_spec, symmetry, meta)
    last_plot = time.perf_counter()

    for epoch in range(state.start_epoch + 1, settings.epochs + 1):
        t0 = time.perf_counter()
        _order_epoch(train_loader, train_sampler, train_ds, settings.seed, epoch)
        loop = (train_model, train_loader, optimizer)
        tot = _train_summed(loop, config, symmetry, settings, dist, epoch, name)
        train_seconds = time.perf_counter() - t0
        val = validate(net, val_loader, config, symmetry, settings, dist)
        is_best = _improves(val, state.best_val, settings.select_by)
        row = _epoch_row(
            epoch,
            tot,
            val,
            has_t=net.has_translation,
            lr=optimizer.param_groups[0]["lr"],
            seconds=time.perf_counter() - t0,
            train_seconds=train_seconds,
            is_best=is_best,
        )
        state.history.append(row)
        if is_best:
            state.best_epoch, state.best_val = epoch, _public(val)
        if dist.is_main:
            _save_epoch(out_dir, net, optimizer, state, epoch, val, common, settings.select_by)
            last = epoch == settings.epochs
            last_plot = _maybe_plot(out_dir, state.history, name, last_plot, force=last)
            log(_epoch_log(name, settings.epochs, row, val))
        barrier(dist)

    if not state.history:
        raise BinposeError(f"{out_dir}: no epochs recorded (epochs={settings.epochs})")
    return FitResult(
        out_dir=out_dir,
        best_epoch=state.best_epoch,
        best=state.best_val or {},
        last=state.history[-1],
        history=state.history,
        epochs_run=max(0, settings.epochs - state.start_epoch),
        resumed_from=state.resumed_from,
        seconds=time.perf_counter() - t_start,
    )
