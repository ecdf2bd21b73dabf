"""``binpose train --init CK``: start a run from a trained model's weights (fine-tuning).

The documented use is ``binpose train REAL_ROOT --real-only --init pretrained``: the model
shipped with binpose (trained on simulated scans) replaces the ImageNet weights the paper
started from. The run keeps the initial model's input spec (size, channels and the
normalisation statistics its weights were trained with) and its head; anything that
contradicts them is refused with both sides named.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from binpose.checkpoint import load_checkpoint
from binpose.errors import BinposeError, CheckpointError

if TYPE_CHECKING:
    import torch

    from binpose.checkpoint import Checkpoint
    from binpose.rotations.configs import RotationConfig
    from binpose.training.runs import TrainOptions

__all__ = ["check_init_compatible", "init_state_dict", "load_init_checkpoint"]


def load_init_checkpoint(ref: str) -> Checkpoint:
    """The checkpoint ``--init`` names (a file, or ``pretrained``).

    Raises:
        BinposeError: the file is missing or unusable (the message names it).
    """

    if str(ref).lower().endswith(".onnx"):
        raise BinposeError(
            f"--init {ref}: an ONNX model holds no trainable weights; start from the .pt "
            "it was exported from"
        )
    try:
        ckpt = load_checkpoint(ref)
        _ = ckpt.config, ckpt.input_spec  # validate the parts a run takes over
    except CheckpointError as exc:
        raise BinposeError(f"--init {ref}: {exc}") from exc
    return ckpt


def check_init_compatible(
    ckpt: Checkpoint, opts: TrainOptions, configs: Sequence[RotationConfig]
) -> None:
    """Refuse an ``--init`` checkpoint whose head, network or input differs from the run's.

    Args:
        ckpt: the loaded initial ``Checkpoint``.
        opts: the run's ``TrainOptions`` (``width``, ``height``, ``channels``, ``trunk``,
            ``head_type``, ``translation``, ``weights``).
        configs: the resolved rotation configs the run trains.

    Raises:
        BinposeError: naming what the checkpoint has and what the run asks for.
    """
    ref = f"--init {opts.init} ({ckpt.path})"
    cfg = ckpt.config
    problems = []
    other = [c for c in configs if c.id != cfg.id]
    if other:
        asked = ", ".join(f"{c.id} {c.name}" for c in configs)
        problems.append(f"its head is {cfg.id} {cfg.name}, this run trains {asked} (--head)")
    spec = ckpt.input_spec
    if (opts.width, opts.height) != (spec.width, spec.height):
        problems.append(
            f"its input is {spec.width}x{spec.height}, this run asks for "
            f"{opts.width}x{opts.height} (--width/--height)"
        )
    if opts.channels not in (None, "auto", spec.channels):
        try:
            spec.channel_indices(opts.channels)  # a subset keeps its filters and statistics
        except ValueError as exc:
            problems.append(
                f"its channels are {spec.channels}, this run asks for {opts.channels} "
                f"(--channels): {exc}"
            )
    kw = ckpt.model_kwargs
    run_kw = {"trunk": opts.trunk, "head": opts.head_type, "translation": opts.translation}
    for key, value in run_kw.items():
        if kw.get(key) != value:
            problems.append(f"its {key} is {kw.get(key)!r}, this run asks for {value!r}")
    if opts.weights is not None:
        problems.append("--weights and --init both give initial weights; choose one")
    if problems:
        raise BinposeError(f"{ref} does not fit this run: " + "; ".join(problems))


def init_state_dict(ckpt: Checkpoint, channels: str) -> dict[str, torch.Tensor]:
    """The initial checkpoint's weights for a run on ``channels``.

    With the checkpoint's own channels this is its state-dict; with a subset of them (an
    ``xyzn`` run started from an ``xyzin`` model) the first convolution keeps the filters
    of the kept channels, in the run's channel order, and drops the others. Every other
    weight is taken unchanged.

    Args:
        ckpt: the loaded initial ``Checkpoint``.
        channels: the run's channel set (a key of ``binpose.data.spec.CHANNEL_SETS``).

    Returns:
        A state-dict for ``build_model(..., in_channels=len(channels))``.
    """
    state = dict(ckpt.state_dict)
    spec = ckpt.input_spec
    if channels == spec.channels:
        return state
    keep = list(spec.channel_indices(channels))
    for key in [k for k in state if k.endswith("conv1.weight") and state[k].ndim == 4]:
        if state[key].shape[1] == spec.num_channels:
            state[key] = state[key][:, keep].clone().contiguous()
    return state
