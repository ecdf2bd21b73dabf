"""The ResNet18 trunk (torchvision), cut after ``layer3`` or kept whole.

Why torchvision: it is the ResNet18 the paper used, and a user's ImageNet weight file
(a torchvision ``resnet18`` state-dict) loads into it key for key.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["TRUNK_FEATURES", "ResNetTrunk", "adapt_first_conv"]

TRUNK_FEATURES = {"layer3": 256, "full": 512}
"""Feature width after global average pooling, per trunk option."""


class ResNetTrunk(nn.Module):
    """ResNet18 up to ``layer3`` (stride 16) or ``layer4`` (stride 32) + global average pool.

    Args:
        in_channels: input channels (3 = XYZ, 4 = XYZ + intensity).
        trunk: ``"layer3"`` (256 features, the paper) or ``"full"`` (512 features).

    Shapes:
        forward: x (N, C, H, W) float -> (N, F) float, F = ``TRUNK_FEATURES[trunk]``.
    """

    def __init__(self, in_channels: int = 3, trunk: str = "layer3") -> None:
        super().__init__()
        if trunk not in TRUNK_FEATURES:
            raise ValueError(f"trunk must be one of {sorted(TRUNK_FEATURES)}, got {trunk!r}")
        if in_channels < 1:
            raise ValueError(f"in_channels must be >= 1, got {in_channels}")
        from torchvision.models import resnet18

        net = resnet18(weights=None)
        if in_channels != 3:
            net.conv1 = nn.Conv2d(in_channels, 64, kernel_size=7, stride=2, padding=3, bias=False)
            nn.init.kaiming_normal_(net.conv1.weight, mode="fan_out", nonlinearity="relu")
        self.in_channels = in_channels
        self.trunk = trunk
        self.out_features = TRUNK_FEATURES[trunk]
        self.conv1, self.bn1, self.relu, self.maxpool = net.conv1, net.bn1, net.relu, net.maxpool
        self.layer1, self.layer2, self.layer3 = net.layer1, net.layer2, net.layer3
        self.layer4 = net.layer4 if trunk == "full" else None
        self.pool = nn.AdaptiveAvgPool2d(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer3(self.layer2(self.layer1(x)))
        if self.layer4 is not None:
            x = self.layer4(x)
        return torch.flatten(self.pool(x), 1)

    def load_imagenet(self, state_dict: dict[str, torch.Tensor]) -> list[str]:
        """Load a torchvision ``resnet18`` state-dict (ImageNet) into this trunk.

        The first convolution is adapted to ``in_channels`` by :func:`adapt_first_conv`;
        ``fc.*`` and, for the layer3 trunk, ``layer4.*`` are not used.

        Returns:
            The names of this trunk's parameters/buffers that the file did not provide
            (empty for a complete resnet18 file).

        Raises:
            ValueError: when the file is not a resnet18 state-dict (shape mismatch).
        """
        own = self.state_dict()
        new: dict[str, torch.Tensor] = {}
        for key, value in state_dict.items():
            if key not in own:
                continue  # fc.*, layer4.* for the cut trunk
            if key == "conv1.weight":
                value = adapt_first_conv(value, self.in_channels)
            if tuple(value.shape) != tuple(own[key].shape):
                raise ValueError(
                    f"weight {key!r} has shape {tuple(value.shape)}, the ResNet18 trunk "
                    f"expects {tuple(own[key].shape)}: not a torchvision resnet18 state-dict"
                )
            new[key] = value.to(own[key].dtype)
        missing = sorted(set(own) - set(new))
        self.load_state_dict(new, strict=False)
        return missing


def adapt_first_conv(weight: torch.Tensor, in_channels: int) -> torch.Tensor:
    """Adapt an RGB first-conv kernel to ``in_channels`` inputs.

    Channels 0..2 keep the RGB filters (XYZ take the place of RGB); every extra channel
    (the intensity) gets the mean of the three RGB filters, the usual choice for a gray
    channel. Fewer than 3 channels keep the first ones.

    Args:
        weight: (64, 3, 7, 7) the ImageNet conv1 kernel.
        in_channels: wanted input channels.

    Returns:
        (64, in_channels, 7, 7) kernel.
    """
    if weight.ndim != 4:
        raise ValueError(f"conv1 weight must be (O, I, kH, kW), got {tuple(weight.shape)}")
    if weight.shape[1] == in_channels:
        return weight
    if in_channels <= weight.shape[1]:
        return weight[:, :in_channels].clone()
    extra = weight.mean(dim=1, keepdim=True).expand(-1, in_channels - weight.shape[1], -1, -1)
    return torch.cat([weight, extra], dim=1).contiguous()
