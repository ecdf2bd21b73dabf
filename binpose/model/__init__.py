"""The pose network: a torchvision ResNet18 trunk with one head per output.

``build_model(rotation_config, in_channels)`` is the one constructor; the trainer, the
checkpoint loader and the cube benchmark all go through it. The model never looks at a
representation's name: the rotation head's width is ``rotation_config.representation.dim``.

torch/torchvision are imported inside the submodules, which this package loads lazily, so
``import binpose.model`` stays cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from binpose._lazy import lazy_exports

__all__ = ["HEAD_TYPES", "TRUNKS", "PoseNet", "build_model", "load_imagenet_state_dict"]

TRUNKS = ("layer3", "full")
"""``layer3``: cut after ResNet18's layer3 (256 features, the paper); ``full``: 512."""

HEAD_TYPES = ("linear", "mlp")
"""``linear``: one linear layer (the rotation paper); ``mlp``: Linear-ReLU-Linear (bin paper)."""

if TYPE_CHECKING:  # pragma: no cover
    from binpose.model.build import build_model, load_imagenet_state_dict
    from binpose.model.network import PoseNet

__getattr__, __dir__ = lazy_exports(
    __name__,
    {"build_model": ".build", "load_imagenet_state_dict": ".build", "PoseNet": ".network"},
)
