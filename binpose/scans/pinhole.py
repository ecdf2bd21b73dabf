"""The pinhole camera behind an organised scan, recovered from the scan itself.

A structured-light scanner's organised cloud holds, at pixel (u, v), a point on that
pixel's ray, so ``u = fx * X / Z + cx`` and ``v = fy * Y / Z + cy`` hold for every valid
pixel: a least-squares fit gives the intrinsics without a calibration file. When the fit
does not explain the grid to :data:`PINHOLE_MAX_RMS_PX` (an unorganised or resampled
cloud), there is no pinhole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PINHOLE_MAX_RMS_PX", "Pinhole", "fit_pinhole"]

PINHOLE_MAX_RMS_PX = 0.5
"""A fitted pinhole explains an organised grid when its RMS residual is below this (px)."""


@dataclass(frozen=True)
class Pinhole:
    """Pinhole intrinsics in pixels (pixel centres at integer coordinates).

    Attributes:
        fx, fy: focal lengths, px.
        cx, cy: principal point, px.
        width, height: the image size, px.
        rms_px: RMS residual of the fit, px.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    rms_px: float

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def fit_pinhole(xyz: np.ndarray, valid: np.ndarray, max_points: int = 20_000) -> Pinhole | None:
    """Fit the pinhole of an organised scan (see the module docstring).

    Args:
        xyz: (H, W, 3) points, camera frame, mm.
        valid: (H, W) bool, True where a point was measured.
        max_points: a regular subsample of at most this many valid pixels is used.

    Returns:
        The :class:`Pinhole`, or None when fewer than 50 valid pixels or the fit's RMS
        residual reaches :data:`PINHOLE_MAX_RMS_PX` in u or v.
    """
    xyz = np.asarray(xyz)
    valid = np.asarray(valid, dtype=bool)
    v_idx, u_idx = np.nonzero(valid & (xyz[..., 2] > 0))
    if len(u_idx) < 50:
        return None
    if len(u_idx) > max_points:  # a regular subsample is plenty for four numbers
        step = len(u_idx) // max_points + 1
        v_idx, u_idx = v_idx[::step], u_idx[::step]
    p = xyz[v_idx, u_idx].astype(np.float64)
    a, b = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    sols, rms_all = [], []
    for coord, pix in ((a, u_idx), (b, v_idx)):
        A = np.stack([coord, np.ones_like(coord)], axis=1)
        sol, *_ = np.linalg.lstsq(A, pix.astype(np.float64), rcond=None)
        rms = float(np.sqrt(np.mean((A @ sol - pix) ** 2)))
        if not (rms < PINHOLE_MAX_RMS_PX and sol[0] > 0):
            return None
        sols.append(sol)
        rms_all.append(rms)
    (fx, cx), (fy, cy) = sols
    H, W = valid.shape
    return Pinhole(float(fx), float(fy), float(cx), float(cy), W, H, max(rms_all))
