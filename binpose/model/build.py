"""``build_model``: the one constructor of the pose network."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from binpose.errors import BinposeError

if TYPE_CHECKING:
    import torch
    from numpy.typing import ArrayLike

    from binpose.model.network import PoseNet
    from binpose.rotations.configs import RotationConfig

__all__ = ["build_model", "load_imagenet_state_dict"]

log = logging.getLogger(__name__)


def build_model(
    rotation_config: RotationConfig,
    in_channels: int,
    trunk: str = "layer3",
    head: str = "linear",
    translation: bool = True,
    weights_path: str | Path | None = None,
    t_mean: ArrayLike | None = None,
    t_std: ArrayLike | None = None,
) -> PoseNet:
    """Build the pose network for one rotation config.

    Args:
        rotation_config: a ``binpose.rotations.RotationConfig``; only
            ``rotation_config.representation.dim`` is used (the model never branches on
            the representation's name).
        in_channels: the input spec's channel count: 3 (XYZ), 4 (XYZ + intensity), 6 or 7 (the
            same + the surface normal).
        trunk: ``"layer3"`` (ResNet18 cut after layer3, 256 features: the paper) or
            ``"full"`` (512 features).
        head: ``"linear"`` (the paper) or ``"mlp"`` (the bin paper's small MLP).
        translation: build the translation head (t in mm).
        weights_path: optional torchvision ``resnet18`` ImageNet state-dict file, loaded with
            ``torch.load(weights_only=True)``; the first conv gets the mean RGB filter for a
            4th channel. ``None``: random initialisation (logged).
        t_mean: (3,) mm train-split translation mean (de-normalisation buffer).
        t_std: (3,) mm train-split translation std.

    Returns:
        A :class:`binpose.model.network.PoseNet` in training mode on the CPU.

    Raises:
        BinposeError: when ``weights_path`` cannot be read or is not a resnet18 state-dict.
    """
    from binpose.model import HEAD_TYPES, TRUNKS
    from binpose.model.network import PoseNet

    if trunk not in TRUNKS:
        raise ValueError(f"trunk must be one of {TRUNKS}, got {trunk!r}")
    if head not in HEAD_TYPES:
        raise ValueError(f"head must be one of {HEAD_TYPES}, got {head!r}")
    try:
        dim = int(rotation_config.representation.dim)
    except AttributeError as exc:
        raise ValueError(
            f"rotation_config must be a RotationConfig (with .representation.dim), "
            f"got {type(rotation_config).__name__}"
        ) from exc
    model = PoseNet(
        dim,
        in_channels=in_channels,
        trunk=trunk,
        head=head,
        translation=translation,
        t_mean=t_mean,
        t_std=t_std,
    )
    if weights_path is None:
        log.info("model: ResNet18 (%s trunk), random initialisation", trunk)
    else:
        state = load_imagenet_state_dict(weights_path)
        try:
            missing = model.trunk.load_imagenet(state)
        except ValueError as exc:
            raise BinposeError(f"{weights_path}: {exc}") from exc
        if missing:
            raise BinposeError(
                f"{weights_path}: not a complete torchvision resnet18 state-dict "
                f"(missing {', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''})"
            )
        log.info("model: ResNet18 (%s trunk), ImageNet weights from %s", trunk, weights_path)
    return model


def load_imagenet_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """Read a torchvision resnet18 state-dict file safely (``weights_only=True``).

    Raises:
        BinposeError: naming the file when it is missing or not a plain state-dict.
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise BinposeError(f"{path}: no such weights file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, foreign pickle, unsafe globals
        raise BinposeError(f"{path}: cannot read as a torch state-dict ({exc})") from exc
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise BinposeError(f"{path}: not a state-dict of tensors (a torchvision resnet18 file)")
    return state
