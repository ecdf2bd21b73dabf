"""PoseNet: trunk + rotation head + (optional) translation head with mm de-normalisation."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from binpose.model.heads import make_head
from binpose.model.resnet import ResNetTrunk

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["PoseNet"]


class PoseNet(nn.Module):
    """ResNet18 trunk, one rotation head, optionally one translation head.

    The translation head regresses the *normalised* translation ``(t - t_mean) / t_std``
    (train-split statistics, per axis); the module de-normalises with the buffers
    ``t_mean`` / ``t_std`` (mm), so ``forward`` returns millimetres and no consumer
    rescales. The buffers travel in the state-dict, hence in every checkpoint.

    Args:
        rotation_dim: raw output size of the rotation head (a representation's ``dim``).
        in_channels: input channels C (3 = XYZ, 4 = XYZ + intensity).
        trunk: ``"layer3"`` or ``"full"``.
        head: ``"linear"`` or ``"mlp"``.
        translation: whether to build the translation head.
        t_mean: (3,) mm, train-split mean translation (default zeros).
        t_std: (3,) mm, train-split standard deviation (default ones), each > 0.
    """

    def __init__(
        self,
        rotation_dim: int,
        in_channels: int = 3,
        trunk: str = "layer3",
        head: str = "linear",
        translation: bool = True,
        t_mean: ArrayLike | None = None,
        t_std: ArrayLike | None = None,
    ) -> None:
        super().__init__()
        self.trunk = ResNetTrunk(in_channels, trunk)
        feats = self.trunk.out_features
        self.rotation_head = make_head(feats, int(rotation_dim), head)
        self.translation_head = make_head(feats, 3, head) if translation else None
        mean = torch.zeros(3) if t_mean is None else torch.as_tensor(t_mean, dtype=torch.float32)
        std = torch.ones(3) if t_std is None else torch.as_tensor(t_std, dtype=torch.float32)
        if mean.shape != (3,) or std.shape != (3,):
            raise ValueError(
                f"t_mean and t_std must be (3,) mm, got {tuple(mean.shape)}, {tuple(std.shape)}"
            )
        if not bool(torch.all(std > 0)) or not bool(torch.all(torch.isfinite(mean))):
            raise ValueError(f"t_std must be > 0 and t_mean finite, got {std}, {mean}")
        self.t_mean: torch.Tensor
        self.t_std: torch.Tensor
        self.register_buffer("t_mean", mean.clone())
        self.register_buffer("t_std", std.clone())
        self.model_kwargs: dict[str, int | str | bool] = {
            "in_channels": int(in_channels),
            "trunk": trunk,
            "head": head,
            "translation": bool(translation),
        }

    @property
    def has_translation(self) -> bool:
        return self.translation_head is not None

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Raw rotation output and translation in mm.

        Args:
            x: (N, C, H, W) float network input (``binpose.data.prepare_input``).

        Returns:
            ``{"rotation": (N, dim) raw, "translation": (N, 3) mm, camera frame}``, both
            float32; without a translation head the ``"translation"`` key is absent.
        """
        if x.ndim != 4 or x.shape[1] != self.trunk.in_channels:
            raise ValueError(
                f"expected input (N, {self.trunk.in_channels}, H, W), got {tuple(x.shape)}"
            )
        f = self.trunk(x)
        # Outputs are float32 even under bf16 autocast: a bf16 translation in mm would
        # round to 8 mm steps at 1.2 m.
        out = {"rotation": self.rotation_head(f).float()}
        if self.translation_head is not None:
            t_norm = self.translation_head(f).float()
            out["translation"] = t_norm * self.t_std + self.t_mean
        return out

    def translation_mm_to_normalized(self, t_mm: torch.Tensor) -> torch.Tensor:
        """(..., 3) mm -> (..., 3) normalised with the train-split statistics."""
        return (t_mm - self.t_mean) / self.t_std
