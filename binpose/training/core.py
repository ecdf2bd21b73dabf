"""The epoch core shared by the bin trainer and the cube benchmark.

Both :func:`binpose.training.loop.fit` (bin scans, DataLoader batches, a translation head,
checkpoints a Predictor can load) and :func:`synthetic.training.train_config` (the rotation
paper's cube images, in-memory batches, rotation only) train with the same pieces:

- :func:`train_epoch_core`: one pass of optimisation steps: the forward pass under autocast,
  the caller's loss, the learning rate of the step, the NaN policy, the backward pass and
  the step; losses are summed on the device and the training rotation errors decoded once at
  the end (no per-step synchronisation on a GPU unless the NaN policy needs it);
- :func:`eval_batches`: the evaluation forward pass (eval mode, no gradients, autocast), the
  one path of the bin validation and of the cube benchmark's validation and test sets;
- :class:`ResumeState` with :func:`save_train_state` / :func:`load_train_state`: what a
  resumable ``last.pt`` holds, in one layout. A bin checkpoint (:mod:`binpose.checkpoint`)
  stores the same keys (``weights``, ``optimizer``, ``epoch``, ``rng_state``,
  ``metrics.history`` / ``best_epoch`` / ``best_val``) beside its self-description, so
  :func:`load_train_state` reads either;
- :func:`resume_run`: the one resume of both drivers: read ``last.pt``, ask the driver what
  changed since, then refuse (``binpose train``) or start over (the cube benchmark).

NaN policy (:data:`NAN_POLICIES`): ``"raise"`` (the bin trainer: a non-finite epoch loss
stops the run with a hint; the steps are not checked one by one) or ``"skip"`` (the cube
benchmark, where a representation's loss can be undefined for a rare output: the step is
not taken, counted in ``EpochSums.skipped``, and left out of the training error).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from binpose.errors import BinposeError, CheckpointError
from binpose.io_utils import atomic_path
from binpose.jsontypes import JsonDict
from binpose.metrics import rotation_error_deg

if TYPE_CHECKING:
    from torch.optim.optimizer import StateDict

    from binpose.rotations.configs import RotationConfig
    from binpose.symmetry import SymmetryGroup

__all__ = [
    "NAN_POLICIES",
    "EpochSums",
    "LossFn",
    "ResumeState",
    "Resumed",
    "StepSettings",
    "autocast_context",
    "eval_batches",
    "load_train_state",
    "resume_run",
    "rotation_errors_deg",
    "save_train_state",
    "to_device",
    "train_epoch_core",
]

NAN_POLICIES = ("raise", "skip")
"""What a non-finite loss does: stop the run (``raise``) or skip the step (``skip``)."""

_BAR = {"dynamic_ncols": True, "mininterval": 0.5}
"""tqdm settings of the training bars."""

TRAIN_STATE_FORMAT = "binpose-train-state"
TRAIN_STATE_VERSION = 1

LossFn = Callable[
    [dict[str, torch.Tensor], dict[str, Any]], tuple[torch.Tensor, dict[str, torch.Tensor]]
]
"""``loss_fn(out, batch) -> (loss, parts)``: ``out`` the model's outputs (``"rotation"``
(B, dim), optionally ``"translation"`` (B, 3) mm), ``batch`` the batch on the device; ``loss``
the scalar to minimise, ``parts`` named scalar tensors summed per sample (e.g. ``"rot"``)."""


@dataclass(frozen=True)
class StepSettings:
    """How one optimisation step runs.

    Attributes:
        device: ``"cpu"`` or ``"cuda"`` / ``"cuda:N"``.
        precision: ``"fp32"`` or ``"bf16"`` (autocast for the forward pass; the losses are
            computed in float32 by the caller).
        channels_last: move the batch's ``"input"`` to the channels-last memory format.
        nan_policy: ``"raise"`` or ``"skip"`` (see the module docstring).
    """

    device: str = "cpu"
    precision: str = "fp32"
    channels_last: bool = False
    nan_policy: str = "raise"

    def __post_init__(self) -> None:
        if self.precision not in ("fp32", "bf16"):
            raise ValueError(f"precision must be 'fp32' or 'bf16', got {self.precision!r}")
        if self.nan_policy not in NAN_POLICIES:
            raise ValueError(f"nan_policy must be one of {NAN_POLICIES}, got {self.nan_policy!r}")


@dataclass
class EpochSums:
    """What one pass of :func:`train_epoch_core` measured.

    Attributes:
        loss: sum over the samples of the loss (divide by ``n`` for the mean).
        parts: the same sums for each named part of the loss (``LossFn``'s ``parts``).
        n: samples of the steps taken.
        skipped: steps skipped for a non-finite loss (``nan_policy="skip"``).
        rot_errors_deg: (n,) float64 training rotation errors of the steps taken (decoded
            outputs against the labels, symmetry-aware), degrees.
    """

    loss: float
    parts: dict[str, float]
    n: int
    skipped: int
    rot_errors_deg: np.ndarray


def autocast_context(device: str, precision: str) -> contextlib.AbstractContextManager:
    """``torch.autocast`` for bf16 on ``device``'s type, or a no-op for fp32."""
    if precision == "bf16":
        return torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def to_device(batch: Mapping[str, Any], device: str, channels_last: bool) -> dict[str, Any]:
    """A batch with its tensors on ``device`` (``"input"`` channels-last when asked)."""
    out = {}
    for k, v in batch.items():
        if isinstance(v, torch.Tensor):
            v = v.to(device, non_blocking=True)
            if k == "input" and channels_last:
                v = v.contiguous(memory_format=torch.channels_last)
        out[k] = v
    return out


def rotation_errors_deg(
    config: RotationConfig, raw: torch.Tensor, R_gt: torch.Tensor, symmetry: SymmetryGroup
) -> np.ndarray:
    """Symmetry-aware geodesic errors of raw head outputs.

    Args:
        config: the rotation config whose representation decodes ``raw``.
        raw: (N, dim) head outputs.
        R_gt: (N, 3, 3) label rotations ``R_cam_obj``.
        symmetry: the object's symmetry group (elements act on the right).

    Returns:
        (N,) float64 errors, degrees.
    """

    R_pred = config.representation.decode(raw.detach().float())
    err = rotation_error_deg(R_pred.double().cpu(), R_gt.double().cpu(), symmetry)
    return np.asarray(err.numpy() if isinstance(err, torch.Tensor) else err, dtype=np.float64)


def train_epoch_core(
    model: torch.nn.Module,
    batches: Iterable[Mapping[str, Any]],
    optimizer: torch.optim.Optimizer,
    loss_fn: LossFn,
    settings: StepSettings,
    *,
    config: RotationConfig,
    symmetry: SymmetryGroup,
    lr_at: Callable[[int], float] | None = None,
    max_steps: int | None = None,
    total: int | None = None,
    desc: str = "",
    progress: bool = False,
) -> EpochSums:
    """One pass of optimisation steps over ``batches``.

    Args:
        model: the network (train mode is set here); outputs ``{"rotation", ...}``.
        batches: dicts with ``"input"`` (B, C, H, W) and ``"R"`` (B, 3, 3) labels, plus
            whatever ``loss_fn`` reads (e.g. ``"t"`` (B, 3) mm).
        optimizer: the optimiser over the model's parameters.
        loss_fn: see :data:`LossFn`.
        settings: device, precision, channels-last, NaN policy.
        config: the rotation config (decodes the training rotation errors).
        symmetry: the symmetry group of those errors.
        lr_at: the learning rate of step k of this pass (None: leave the optimiser's).
        max_steps: stop after this many steps (benchmarks).
        total: the number of batches, for the progress bar (default ``len(batches)``).
        desc: progress-bar label; also names the run in the NaN error.
        progress: show a tqdm bar with the running loss.

    Returns:
        :class:`EpochSums`.

    Raises:
        BinposeError: ``nan_policy="raise"`` and the pass's loss is not finite.
    """
    from tqdm import tqdm

    model.train()
    dev = settings.device
    loss_sum = torch.zeros((), device=dev)
    part_sums: dict[str, torch.Tensor] = {}
    raws: list[torch.Tensor] = []
    Rs: list[torch.Tensor] = []
    n = skipped = 0
    check_each = settings.nan_policy == "skip"
    sync_bar = not str(dev).startswith("cuda")
    bar = tqdm(batches, total=total, desc=desc, leave=False, disable=not progress, **_BAR)
    for step, batch in enumerate(bar):
        if max_steps is not None and step >= max_steps:
            break
        b = to_device(batch, dev, settings.channels_last)
        with autocast_context(dev, settings.precision):
            out = model(b["input"])
        loss, parts = loss_fn(out, b)
        if lr_at is not None:
            lr = lr_at(step)
            for group in optimizer.param_groups:
                group["lr"] = lr
        optimizer.zero_grad(set_to_none=True)
        if check_each and not bool(torch.isfinite(loss)):
            skipped += 1  # never step on a NaN/inf loss
            continue
        loss.backward()
        optimizer.step()
        bs = int(b["input"].shape[0])
        loss_sum += loss.detach() * bs
        for k, v in parts.items():
            part_sums[k] = part_sums.get(k, torch.zeros((), device=dev)) + v.detach() * bs
        raws.append(out["rotation"].detach())
        Rs.append(b["R"])
        n += bs
        if progress and (sync_bar or step % 20 == 0):
            bar.set_postfix(loss=f"{float(loss_sum) / n:.4f}")  # a sync on a GPU: throttled
    bar.close()
    total_loss = float(loss_sum)
    if settings.nan_policy == "raise" and not math.isfinite(total_loss):
        raise BinposeError(
            f"{desc}: the training loss became {total_loss} (try --precision fp32 or a smaller "
            "learning rate)"
        )
    errors = rotation_errors_deg(config, torch.cat(raws), torch.cat(Rs), symmetry) if raws else None
    return EpochSums(
        loss=total_loss,
        parts={k: float(v) for k, v in part_sums.items()},
        n=n,
        skipped=skipped,
        rot_errors_deg=np.zeros(0) if errors is None else errors,
    )


def eval_batches(
    model: torch.nn.Module, batches: Iterable[Mapping[str, Any]], settings: StepSettings
) -> Iterator[tuple[dict[str, Any], dict[str, torch.Tensor]]]:
    """The evaluation forward pass: ``(batch on the device, model outputs)`` per batch.

    Eval mode (batch-norm running statistics), no gradients; the forward pass runs under
    autocast as ``settings`` says, the caller's code between the batches does not (decode
    the outputs in float32, or enter :func:`autocast_context` itself). The model's former
    mode is restored when the iteration ends or is abandoned.
    """
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            for batch in batches:
                b = to_device(batch, settings.device, settings.channels_last)
                with autocast_context(settings.device, settings.precision):
                    out = model(b["input"])
                yield b, out
    finally:
        model.train(was_training)


@dataclass
class ResumeState:
    """What a resumable run's ``last.pt`` holds besides the weights.

    Attributes:
        epoch: completed epochs.
        history: one dict per completed epoch (the caller's columns).
        optimizer_state: ``optimizer.state_dict()``.
        rng_state: the random state to restore (the bin trainer: the global RNGs of
            :func:`binpose.training.rng.capture_rng_state`; the cube benchmark: its
            shuffling generator, ``{"generator": ByteTensor}``).
        best_epoch: the best epoch so far (0: none judged).
        best_val: its validation metrics (JSON-able), or None.
    """

    epoch: int
    history: list[JsonDict]
    optimizer_state: StateDict
    rng_state: dict[str, Any]
    best_epoch: int = 0
    best_val: JsonDict | None = None
    extra: JsonDict = field(default_factory=dict)

    @classmethod
    def from_payload(cls, payload: Mapping[str, Any]) -> ResumeState:
        """The resume state of a loaded file's dict (a train state or a bin checkpoint).

        Raises:
            CheckpointError: it holds no optimiser or epoch state (e.g. a ``best.pt``).
        """
        if payload.get("optimizer") is None or payload.get("epoch") is None:
            raise CheckpointError("it holds no optimiser/epoch state (not a last.pt)")
        metrics = payload.get("metrics") or {}
        meta = payload.get("meta") or {}
        return cls(
            epoch=int(payload["epoch"]),
            history=list(metrics.get("history", [])),
            optimizer_state=payload["optimizer"],
            rng_state=payload.get("rng_state") or {},
            best_epoch=int(metrics.get("best_epoch", 0) or 0),
            best_val=metrics.get("best_val"),
            extra=dict(meta.get("extra") or {}),
        )

    def metrics(self) -> JsonDict:
        """The ``metrics`` block of the file (history and best epoch)."""
        return {
            "epoch": self.epoch,
            "best_epoch": self.best_epoch,
            "best_val": self.best_val,
            "history": self.history,
        }


def save_train_state(
    path: str | Path, model: torch.nn.Module, state: ResumeState, meta: Mapping[str, object]
) -> Path:
    """Write a resumable training state atomically (the cube benchmark's ``last.pt``).

    Layout: ``{"format": "binpose-train-state", "format_version": 1, "weights",
    "optimizer", "epoch", "rng_state", "metrics": {"epoch", "best_epoch", "best_val",
    "history"}, "meta"}``: the resume keys of a bin checkpoint, without its description
    of the network's input (the cube benchmark's images are not scans).

    Args:
        path: target file.
        model: the network (its ``state_dict()`` is stored).
        state: the epoch, history, optimiser and RNG state.
        meta: JSON-able identity of the run (protocol, seed, ...), compared on resume by
            the caller; ``state.extra`` is stored under ``meta["extra"]``.
    """
    payload = {
        "format": TRAIN_STATE_FORMAT,
        "format_version": TRAIN_STATE_VERSION,
        "weights": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "optimizer": state.optimizer_state,
        "epoch": int(state.epoch),
        "rng_state": state.rng_state,
        "metrics": state.metrics(),
        "meta": {**dict(meta), "extra": dict(state.extra)},
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return Path(path)


def _read_train_payload(path: str | Path, map_location: str | torch.device) -> JsonDict:
    """The dict of a train state or a bin checkpoint file (``weights_only=True``).

    Raises:
        CheckpointError: unreadable, or neither kind of file.
    """
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many kinds for a corrupt file
        raise CheckpointError(f"{path}: not a readable training state ({exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") not in (
        TRAIN_STATE_FORMAT,
        "binpose-checkpoint",
    ):
        raise CheckpointError(f"{path}: not a binpose training state")
    return payload


def load_train_state(
    path: str | Path, map_location: str | torch.device = "cpu"
) -> tuple[dict[str, torch.Tensor], ResumeState, JsonDict]:
    """Read ``(weights, ResumeState, meta)`` from a train state or a bin ``last.pt``.

    Loaded with ``weights_only=True`` (no pickled code runs).

    Raises:
        CheckpointError: the file is unreadable or holds no resume state (e.g. a
            ``best.pt``, which has no optimiser state).
    """
    payload = _read_train_payload(path, map_location)
    try:
        state = ResumeState.from_payload(payload)
    except CheckpointError as exc:
        raise CheckpointError(f"{path}: {exc}") from exc
    meta = dict(payload.get("meta") or {})
    return payload["weights"], state, meta


@dataclass(frozen=True)
class Resumed:
    """An interrupted run to continue (:func:`resume_run`).

    Attributes:
        weights: the network's ``state_dict`` after the last completed epoch.
        state: its :class:`ResumeState` (epoch, history, optimiser, RNG, best so far).
        payload: the whole file's dict (``meta``, and a bin checkpoint's description).
    """

    weights: dict[str, torch.Tensor]
    state: ResumeState
    payload: JsonDict


def resume_run(
    path: str | Path,
    changes: Callable[[JsonDict], list[str]],
    *,
    on_change: str = "refuse",
    map_location: str | torch.device = "cpu",
) -> Resumed | None:
    """The one resume of both training drivers: the run saved in ``path`` to continue.

    Args:
        path: the run's ``last.pt`` (:func:`save_train_state`, or a bin checkpoint).
        changes: given the file's dict, what differs from the run about to start (model,
            data, optimisation, protocol, seed ...), one short phrase each; [] to resume.
        on_change: ``"refuse"`` (``binpose train``: a run never silently continues under
            other settings) or ``"restart"`` (the cube benchmark: a file it cannot use
            is left to be overwritten by a run from epoch 1).
        map_location: where the tensors are loaded.

    Returns:
        The run to continue; None without a file (and, with ``"restart"``, for a file
        that is unreadable, holds no resume state or has changes).

    Raises:
        BinposeError: with ``"refuse"``, an unreadable file, one without a resume state
            (a ``best.pt``) or one with changes; the message names the file and each change.
    """
    if on_change not in ("refuse", "restart"):
        raise ValueError(f"on_change must be 'refuse' or 'restart', got {on_change!r}")
    if not Path(path).is_file():
        return None
    try:
        payload = _read_train_payload(path, map_location)
        state = ResumeState.from_payload(payload)
    except CheckpointError as exc:
        if on_change == "restart":
            return None
        raise BinposeError(f"cannot resume: {path}: {exc}") from exc
    problems = changes(payload)
    if problems:
        if on_change == "restart":
            return None
        raise BinposeError(
            f"{path}: cannot resume this run: "
            + "; ".join(problems)
            + " (train into a new --out folder instead)"
        )
    return Resumed(payload["weights"], state, payload)
