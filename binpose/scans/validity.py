"""Which pixels of a positions image are measurements, and which are physically impossible.

A structured-light scanner writes (0, 0, 0) where it measured nothing. Everything else it
writes is a point in front of the camera within its working range; a value that is not
(non-finite, at or behind the camera, or beyond the range) cannot have come from the
scanner (a corrupt file, a wrong unit, a flipped axis) and is **dropped**: the pixel
becomes invalid (0, 0, 0) and is counted by reason, so that the CLI and the service can
say how much of an input was thrown away and why.

The working range is on the depth Z (camera frame, mm). The default,
:data:`WORKING_RANGE_MM` = 458..2118 mm, is the range of the PhoXi-class scanner of the bin
dataset (``docs``: the dataset format reference; the simulator writes only that range).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["WORKING_RANGE_MM", "DroppedPixels", "check_working_range", "sanitize_positions"]

WORKING_RANGE_MM: tuple[float, float] = (458.0, 2118.0)
"""The scanner's working range on Z (mm): the PhoXi-class scanner of the bin dataset."""


@dataclass(frozen=True)
class DroppedPixels:
    """Pixels of a positions image dropped as physically impossible, by reason.

    Attributes:
        non_finite: a NaN or infinite coordinate.
        z_not_positive: finite, not (0, 0, 0), but Z <= 0 (at or behind the camera).
        out_of_range: finite with Z > 0 but outside the working range.
        working_range_mm: the range that was applied (Z, mm).
    """

    non_finite: int = 0
    z_not_positive: int = 0
    out_of_range: int = 0
    working_range_mm: tuple[float, float] = WORKING_RANGE_MM

    @property
    def total(self) -> int:
        return self.non_finite + self.z_not_positive + self.out_of_range

    def to_dict(self) -> dict[str, object]:
        """JSON-able counts (``total`` included) and the working range."""
        return {
            "total": self.total,
            "non_finite": self.non_finite,
            "z_not_positive": self.z_not_positive,
            "out_of_range": self.out_of_range,
            "working_range_mm": list(self.working_range_mm),
        }

    def describe(self) -> str:
        """One phrase for messages, e.g. ``"dropped 120 pixels: 120 outside 458..2118 mm"``."""
        if not self.total:
            return "no pixel dropped"
        lo, hi = self.working_range_mm
        parts = []
        if self.non_finite:
            parts.append(f"{self.non_finite} non-finite")
        if self.z_not_positive:
            parts.append(f"{self.z_not_positive} with z <= 0 (behind the camera)")
        if self.out_of_range:
            parts.append(f"{self.out_of_range} outside the working range z {lo:g}..{hi:g} mm")
        return f"dropped {self.total} pixels: " + ", ".join(parts)


def check_working_range(z_range_mm: tuple[float, float] | None) -> tuple[float, float]:
    """A validated ``(lo, hi)`` working range in mm (None: :data:`WORKING_RANGE_MM`).

    Raises:
        ValueError: not two finite numbers with ``0 <= lo < hi``.
    """
    if z_range_mm is None:
        return WORKING_RANGE_MM
    try:
        lo, hi = (float(v) for v in z_range_mm)
    except (TypeError, ValueError):
        raise ValueError(f"working range must be two numbers (mm), got {z_range_mm!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise ValueError(f"working range must satisfy 0 <= lo < hi (mm), got {lo:g}..{hi:g}")
    return lo, hi


def sanitize_positions(
    xyz: np.ndarray, z_range_mm: tuple[float, float] | None = None
) -> tuple[np.ndarray, np.ndarray, DroppedPixels]:
    """Clean a positions image: validity mask, impossible pixels zeroed and counted.

    Args:
        xyz: (H, W, 3) points, camera frame, mm, as the file holds them.
        z_range_mm: the working range on Z (mm); None: :data:`WORKING_RANGE_MM`.

    Returns:
        ``(xyz, valid, dropped)``: (H, W, 3) float32 with every invalid pixel exactly 0 (a
        new array when anything changed; the caller's is never modified), (H, W) bool
        True for a measured, possible point, and the :class:`DroppedPixels`.
    """
    lo, hi = check_working_range(z_range_mm)
    xyz = np.asarray(xyz)
    if xyz.ndim != 3 or xyz.shape[2] != 3:
        raise ValueError(f"positions must be (H, W, 3), got shape {xyz.shape}")
    xyz = np.ascontiguousarray(xyz, dtype=np.float32)
    # Per-channel views instead of reductions over the short last axis: ~5x faster.
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
    measured = finite & ((x != 0) | (y != 0) | (z != 0))
    behind = measured & (z <= 0)
    outside = measured & (z > 0) & ((z < lo) | (z > hi))
    valid = measured & ~behind & ~outside
    n_nonfinite = int(valid.size - np.count_nonzero(finite))
    n_behind, n_outside = int(np.count_nonzero(behind)), int(np.count_nonzero(outside))
    if n_nonfinite or n_behind or n_outside:
        xyz = np.where(valid[..., None], xyz, np.float32(0.0))
    return xyz, valid, DroppedPixels(n_nonfinite, n_behind, n_outside, (lo, hi))
