"""Pure-numpy geometry behind the review recordings: boxes, corner checks, point budgets.

Nothing here imports rerun, so the checks that the review report relies on can be tested
(and reused) without a recording. Conventions: matrices act on column vectors,
``T_cam_bin`` maps bin-model coordinates to camera coordinates, everything in mm.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from binpose.scans.stl import box_corners

__all__ = [
    "BinBox",
    "bounds_from_corners",
    "corner_disagreement_mm",
    "downsample_valid",
    "intensity_to_uint8",
    "transform_points",
]


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) transform to points.

    Args:
        T: (4, 4) transform, e.g. ``T_cam_bin`` (bin -> camera, mm).
        points: (..., 3) points in the source frame (mm).

    Returns:
        (..., 3) float64 points in the target frame (mm).
    """
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    if T.shape != (4, 4) or p.shape[-1:] != (3,):
        raise ValueError(f"expected T (4, 4) and points (..., 3), got {T.shape} and {p.shape}")
    return p @ T[:3, :3].T + T[:3, 3]


def _hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Hausdorff distance between two small point sets (N, 3) and (M, 3)."""
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def bounds_from_corners(corners_cam: np.ndarray, T_cam_bin: np.ndarray) -> np.ndarray:
    """The bin-frame box that annotated corners describe.

    Args:
        corners_cam: (8, 3) annotated box corners, camera frame, mm.
        T_cam_bin: (4, 4) the annotation's transform (bin -> camera, mm); inverted as a
            general affine map, so a left-handed one works too.

    Returns:
        (2, 3) float64 ``[min, max]`` of the corners mapped into the bin frame, mm.
    """
    c = np.asarray(corners_cam, dtype=np.float64)
    if c.shape != (8, 3):
        raise ValueError(f"corners must be (8, 3), got {c.shape}")
    local = transform_points(np.linalg.inv(T_cam_bin), c)
    return np.stack([local.min(axis=0), local.max(axis=0)])


def corner_disagreement_mm(
    corners_cam: np.ndarray,
    transforms: Sequence[np.ndarray],
    bounds: np.ndarray | None = None,
) -> float:
    """How far the annotated corners are from the box the transform implies (mm).

    The same measure as ``binpose data check`` (:func:`binpose.scans.check.corners_problem`):

    - with the bin model's bounds (from ``bin.stl``): the symmetric Hausdorff distance
      between the 8 corners and ``T @ corners(bounds)`` (order-free, since the order of
      the corner lines is not fixed);
    - without: the corners mapped into the bin frame must form an axis-aligned box; the
      measure is the largest distance of a corner coordinate from the nearer face of the
      box they span (only the rotational part of a disagreement is visible this way).

    Each transform is tried (the file's and the det-fixed one: which one the annotation
    tool used for a left-handed file is unknown) and the smallest distance is returned.

    Args:
        corners_cam: (8, 3) annotated corners, camera frame, mm.
        transforms: one or more (4, 4) transforms bin -> camera (mm).
        bounds: (2, 3) bin-model bounds ``[min, max]`` in the bin frame (mm), or None.

    Returns:
        The disagreement in mm (0 for a perfectly consistent annotation).
    """
    c = np.asarray(corners_cam, dtype=np.float64)
    if c.shape != (8, 3):
        raise ValueError(f"corners must be (8, 3), got {c.shape}")
    if not transforms:
        raise ValueError("corner_disagreement_mm needs at least one transform")
    best = np.inf
    for T in transforms:
        if bounds is not None:
            b = np.asarray(bounds, dtype=np.float64)
            implied = transform_points(T, box_corners(b[0], b[1]))
            d = _hausdorff(c, implied)
        else:
            local = transform_points(np.linalg.inv(T), c)
            lo, hi = local.min(axis=0), local.max(axis=0)
            d = float(np.minimum(np.abs(local - lo), np.abs(local - hi)).max())
        best = min(best, d)
    return float(best)


def downsample_valid(
    xyz: np.ndarray,
    valid: np.ndarray,
    max_points: int,
    intensity: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """The valid points of a structured scan, thinned to at most ``max_points``.

    Thinning takes every k-th valid pixel in raster order (evenly spaced indices), which
    is deterministic, keeps the scan's spatial coverage and costs one index array.

    Args:
        xyz: (H, W, 3) points, camera frame, mm.
        valid: (H, W) bool validity mask.
        max_points: the budget (>= 1).
        intensity: (H, W) gray values in [0, 1], or None.

    Returns:
        ``(points, gray)``: (N, 3) float32 camera-frame points (mm), N <= max_points, and
        (N,) float32 gray values (or None without an intensity image).
    """
    if max_points < 1:
        raise ValueError(f"max_points must be >= 1, got {max_points}")
    xyz = np.asarray(xyz)
    valid = np.asarray(valid, dtype=bool)
    if xyz.ndim != 3 or xyz.shape[-1] != 3 or valid.shape != xyz.shape[:2]:
        raise ValueError(f"expected xyz (H, W, 3) and valid (H, W), got {xyz.shape}, {valid.shape}")
    idx = np.flatnonzero(valid)
    if len(idx) > max_points:
        idx = idx[np.linspace(0, len(idx) - 1, max_points).round().astype(np.int64)]
    points = xyz.reshape(-1, 3)[idx].astype(np.float32, copy=False)
    gray = None
    if intensity is not None:
        gray = np.asarray(intensity, dtype=np.float32).reshape(-1)[idx]
    return points, gray


def intensity_to_uint8(intensity: np.ndarray) -> np.ndarray:
    """(H, W) gray values in [0, 1] -> (H, W) uint8 (values outside are clipped)."""
    a = np.nan_to_num(np.asarray(intensity, dtype=np.float32), nan=0.0)
    return (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


@dataclass(frozen=True)
class BinBox:
    """The box (and, when known, the mesh) drawn for a bin, in the bin frame (mm).

    Attributes:
        bounds: (2, 3) float64 ``[min, max]`` in the bin frame, mm.
        source: ``"bin.stl"``, ``"corners"`` or ``"default"`` (the dataset's grey box).
        mesh_vertices: (3 * F, 3) float32 triangle soup of ``bin.stl`` (bin frame, mm), or None.
        mesh_path: the STL the mesh came from, or None.
    """

    bounds: np.ndarray
    source: str
    mesh_vertices: np.ndarray | None = None
    mesh_path: Path | None = None
