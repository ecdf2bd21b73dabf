"""Channel stacking, per-channel normalisation, and the statistics of the training split.

The statistics are taken over the **valid pixels only**, at the network's resolution and
after the same validity-aware resize the network sees. The reference statistics
(mean about (-7, -8, 622) mm, std about (223, 166, 681) mm) included the invalid zeros:
with about half the pixels invalid, the mean depth of 622 mm lies where no surface is (the
bins are 800 to 1800 mm away), and the std is inflated by the gap between 0 and the real
depths, so the real surfaces were squeezed into a small part of the normalised range and
the statistics changed with the share of holes in a scan rather than with the geometry.
Over valid pixels the mean is a real depth, the std measures the spread of real surfaces,
and an invalid pixel can be filled with exactly the mean (0 after normalisation, see
:func:`binpose.data.points_to_input`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from binpose.data.resize import DEFAULT_RULE, ResizedPoints, ResizeRule, resize_scan
from binpose.data.spec import CHANNEL_SETS
from binpose.scans.types import Scan

__all__ = [
    "ChannelStats",
    "compute_normalisation",
    "normalise_channels",
    "points_to_channels",
]

MIN_STD = 1e-6
"""A channel whose std is below this (a constant channel) gets std 1.0 instead: it then
maps to 0 everywhere, and no division blows up."""


def points_to_channels(
    xyz: np.ndarray,
    intensity: np.ndarray | None,
    channels: str,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """Stack the channels of ``channels`` into one channel-first array (not normalised).

    Args:
        xyz: (H, W, 3) camera-frame points, mm.
        intensity: (H, W) gray intensity in [0, 1]; needed when ``channels`` has ``"i"``.
        channels: a key of :data:`CHANNEL_SETS` (``"xyz"``, ``"xyzi"``, ``"xyzn"``,
            ``"xyzin"``).
        valid: (H, W) bool, needed for the normal channels (``"n"``): the normals are taken
            from valid neighbours only (0 where undefined).

    Returns:
        (C, H, W) float32: x, y, z in mm [, intensity] [, nx, ny, nz unit normal].
    """
    if channels not in CHANNEL_SETS:
        raise ValueError(f"channels must be one of {sorted(CHANNEL_SETS)}, got {channels!r}")
    xyz = np.asarray(xyz)
    if xyz.ndim != 3 or xyz.shape[2] != 3:
        raise ValueError(f"xyz must be (H, W, 3), got shape {xyz.shape}")
    H, W = xyz.shape[:2]
    out = np.empty((len(CHANNEL_SETS[channels]), H, W), np.float32)
    out[:3] = np.moveaxis(xyz, -1, 0)
    if "i" in channels:
        if intensity is None:
            raise ValueError(f"channels {channels!r} need an intensity image, got None")
        intensity = np.asarray(intensity)
        if intensity.shape != (H, W):
            raise ValueError(f"intensity must be (H, W) = {(H, W)}, got {intensity.shape}")
        out[3] = intensity
    if "n" in channels:
        from binpose.data.normals import organised_normals_chw

        if valid is None:
            raise ValueError(f"channels {channels!r} need the valid mask to compute normals")
        out[-3:], _ = organised_normals_chw(out[:3], valid)
    return out


def normalise_channels(
    stack: np.ndarray,
    valid: np.ndarray,
    mean: Iterable[float],
    std: Iterable[float],
) -> np.ndarray:
    """``(stack - mean) / std`` per channel, then 0 at every invalid pixel, in place.

    Args:
        stack: (C, H, W) float32 channels (mm for x, y, z); modified and returned.
        valid: (H, W) bool.
        mean: C per-channel means (same units as the channels).
        std: C per-channel standard deviations (> 0).

    Returns:
        ``stack``, normalised: valid pixels standardised, invalid pixels exactly 0 (= the
        training mean of every channel).
    """
    C = stack.shape[0]
    m = np.asarray(tuple(mean), np.float32)
    s = np.asarray(tuple(std), np.float32)
    if m.shape != (C,) or s.shape != (C,):
        raise ValueError(f"mean and std need {C} values, got {m.shape} and {s.shape}")
    stack -= m[:, None, None]
    stack /= s[:, None, None]
    stack[:, ~np.asarray(valid, bool)] = 0.0
    return stack


class ChannelStats:
    """Running per-channel mean and variance over valid pixels (Chan et al.'s pooling).

    Each batch of pixels is reduced in float64 to (count, mean, M2) and pooled exactly, so
    the result does not depend on how the pixels were split into scans.
    """

    def __init__(self, channels: str) -> None:
        if channels not in CHANNEL_SETS:
            raise ValueError(f"channels must be one of {sorted(CHANNEL_SETS)}, got {channels!r}")
        self.channels = channels
        C = len(CHANNEL_SETS[channels])
        self.count = 0
        self.mean = np.zeros(C, np.float64)
        self.m2 = np.zeros(C, np.float64)

    def update(self, points: ResizedPoints) -> None:
        """Add the valid pixels of one resized scan."""
        stack = points_to_channels(points.xyz, points.intensity, self.channels, points.valid)
        values = stack[:, np.asarray(points.valid, bool)].astype(np.float64)  # (C, n)
        n = values.shape[1]
        if n == 0:
            return
        b_mean = values.mean(axis=1)
        b_m2 = ((values - b_mean[:, None]) ** 2).sum(axis=1)
        total = self.count + n
        delta = b_mean - self.mean
        self.mean = self.mean + delta * (n / total)
        self.m2 = self.m2 + b_m2 + delta**2 * (self.count * n / total)
        self.count = total

    def result(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(mean, std) per channel; std uses the population formula, floored (MIN_STD)."""
        if self.count == 0:
            raise ValueError("cannot compute normalisation statistics: no valid pixels")
        std = np.sqrt(self.m2 / self.count)
        std = np.where(std < MIN_STD, 1.0, std)
        return tuple(float(v) for v in self.mean), tuple(float(v) for v in std)


def _as_points(
    item: Any, width: int, height: int, with_intensity: bool, rule: ResizeRule
) -> ResizedPoints:
    if isinstance(item, Scan):
        return resize_scan(item, width, height, with_intensity=with_intensity, rule=rule)
    if isinstance(item, tuple) and len(item) in (2, 3):
        xyz, valid = item[0], item[1]
        intensity = item[2] if len(item) == 3 else None
        if with_intensity and intensity is None:
            raise ValueError(
                "channels with intensity need (xyz, valid, intensity) items, got no intensity"
            )
        return rule.apply(xyz, valid, width, height, intensity if with_intensity else None)
    raise ValueError(
        "compute_normalisation items must be Scans or (xyz, valid[, intensity]) tuples, "
        f"got {type(item).__name__}"
    )


def compute_normalisation(
    scans_or_arrays: Iterable[Any],
    channels: str,
    width: int,
    height: int,
    *,
    rule: ResizeRule | None = None,
    progress: bool = False,
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Per-channel mean and std over the valid pixels of the (training) scans.

    Every item is first resized exactly as the network input will be
    (by ``rule``, as :func:`binpose.data.prepare_input` does), so the statistics describe
    what the network sees.

    Args:
        scans_or_arrays: :class:`~binpose.scans.Scan` objects, :class:`ResizedPoints`, or
            ``(xyz (H, W, 3) mm, valid (H, W) bool[, intensity (H, W)])`` tuples, any size.
        channels: a key of ``CHANNEL_SETS`` (``"xyz"``, ``"xyzi"``, ``"xyzn"``, ``"xyzin"``).
        width: network input width in pixels.
        height: network input height in pixels.
        rule: the :class:`~binpose.data.ResizeRule`; None: the default one.
        progress: show a tqdm bar.

    Returns:
        ``(mean, std)``: two tuples of C floats (mm for x, y, z; intensity units for i).

    Raises:
        ValueError: unknown channels, bad items, or no valid pixel at all.
        ScanFormatError: a Scan lacks the intensity that ``channels`` asks for.
    """
    stats = ChannelStats(channels)
    with_intensity = "i" in channels
    rule = DEFAULT_RULE if rule is None else rule
    items: Iterable[Any] = scans_or_arrays
    if progress:
        from tqdm.auto import tqdm

        items = tqdm(items, desc="normalisation statistics", unit="scan")
    for item in items:
        stats.update(_as_points(item, width, height, with_intensity, rule))
    return stats.result()
