"""Rigid transforms as 4x4 homogeneous matrices (numpy, float64)."""

from __future__ import annotations

import numpy as np

__all__ = ["rt_to_transform"]


def rt_to_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The homogeneous transform of a rotation and a translation.

    Args:
        R: (3, 3) rotation, e.g. ``R_cam_bin`` (bin -> camera).
        t: (3,) translation in mm, in the target frame (e.g. ``t_cam_bin_mm``).

    Returns:
        (4, 4) float64 ``[[R, t], [0, 0, 0, 1]]``.
    """
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T
