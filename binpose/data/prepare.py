"""THE preprocessing path: a Scan to the network's input tensor.

Training (:class:`binpose.data.BinScanDataset`), the Predictor, the service and the viewer
all call :func:`prepare_input` (or, for the dataset, its two halves
:func:`scan_to_points` and :func:`points_to_input`, with augmentation in between), with the
:class:`~binpose.data.InputSpec` read from the checkpoint. There is no second
implementation anywhere, so a model never sees at serving time an input prepared
differently from the one it was trained on.

The steps:

1. :func:`scan_to_points`: validity-aware resize to ``(spec.width, spec.height)`` by the
   spec's :class:`~binpose.data.ResizeRule`, intensity included when the spec asks for it.
2. :func:`points_to_input`: stack the channels, ``(value - mean) / std`` per channel,
   and set every invalid pixel to 0 in every channel.

Why invalid = 0 *after* normalisation: 0 is the training mean of each channel, the most
neutral value an input can take; a convolution sees no signal there, and batch statistics
stay unbiased. Filling before normalisation, as the reference did with (0, 0, 0) mm,
turns each hole into a strong fake surface (Z = 0 mm is about -1.8 std from the valid
mean): the network had to learn to ignore it. A separate validity channel is not added:
the all-channels-exactly-0 pattern already marks holes (a valid pixel that hits the mean
in all channels to float precision has probability zero), and not adding one keeps the
paper's 3-channel input (4 with intensity, 6 or 7 with the surface normals) and its
ImageNet-style first layer.

A spec that asks for ``"xyzi"`` and a scan without an intensity image is an error
(:class:`~binpose.errors.ScanFormatError` naming the scan), not a silent fill: filling
with the mean would feed the network an input it never saw in training.
"""

from __future__ import annotations

import numpy as np

from binpose.data.normalise import normalise_channels, points_to_channels
from binpose.data.resize import ResizedPoints, resize_scan
from binpose.data.spec import InputSpec
from binpose.scans.types import Scan

__all__ = ["points_to_input", "prepare_input", "resize_scan", "scan_to_points"]


def scan_to_points(scan: Scan, spec: InputSpec) -> ResizedPoints:
    """Step 1 of :func:`prepare_input`: the validity-aware resize that ``spec`` fixes.

    Returns:
        :class:`ResizedPoints` at (spec.height, spec.width); intensity only when
        the spec's channels include it (``"xyzi"``, ``"xyzin"``).
    """
    return resize_scan(
        scan, spec.width, spec.height, with_intensity=spec.uses_intensity, rule=spec.resize_rule
    )


def points_to_input(
    xyz: np.ndarray, valid: np.ndarray, intensity: np.ndarray | None, spec: InputSpec
) -> np.ndarray:
    """Step 2 of :func:`prepare_input`: channels, normalisation, invalid pixels to 0.

    The dataset calls it on cached (and possibly augmented) resized arrays.

    Args:
        xyz: (spec.height, spec.width, 3) camera-frame points, mm.
        valid: (spec.height, spec.width) bool.
        intensity: (spec.height, spec.width) in [0, 1], or None when ``spec`` is ``"xyz"``.
        spec: the input spec (channels, mean, std).

    Returns:
        (C, H, W) float32, C = ``spec.num_channels``: the normalised channels, exactly 0 at
        invalid pixels.
    """
    xyz = np.asarray(xyz)
    if xyz.shape != (spec.height, spec.width, 3):
        raise ValueError(
            f"xyz must be (H, W, 3) = {(spec.height, spec.width, 3)} for this spec, got {xyz.shape}"
        )
    valid = np.asarray(valid, bool)
    if valid.shape != (spec.height, spec.width):
        raise ValueError(
            f"valid must be (H, W) = {(spec.height, spec.width)} for this spec, got {valid.shape}"
        )
    stack = points_to_channels(
        xyz, intensity if spec.uses_intensity else None, spec.channels, valid
    )
    return normalise_channels(stack, valid, spec.mean, spec.std)


def prepare_input(scan: Scan, spec: InputSpec) -> np.ndarray:
    """THE one preprocessing path: a scan to the network's input.

    Args:
        scan: a :class:`~binpose.scans.Scan` (any resolution; xyz in mm, camera frame).
        spec: the :class:`~binpose.data.InputSpec` (from the checkpoint).

    Returns:
        (C, H, W) float32 with C, H, W = ``spec.shape``: resized (validity-aware),
        normalised with the spec's training statistics, 0 at invalid pixels.

    Raises:
        ScanFormatError: the spec needs intensity and the scan has none.

    Example:
        >>> import numpy as np
        >>> from binpose.scans.types import Scan
        >>> xyz = np.zeros((8, 8, 3), np.float32); xyz[..., 2] = 1000.0
        >>> scan = Scan(path="s.txt", xyz=xyz, valid=np.ones((8, 8), bool))
        >>> spec = InputSpec(4, 4, "xyz", mean=(0, 0, 900), std=(1, 1, 100))
        >>> prepare_input(scan, spec)[2, 0, 0]
        np.float32(1.0)
    """
    points = scan_to_points(scan, spec)
    return points_to_input(points.xyz, points.valid, points.intensity, spec)
