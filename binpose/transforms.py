"""Rigid transforms as 4x4 homogeneous matrices (numpy, float64)."""

from __future__ import annotations

import numpy as np

__all__ = ["rotmat_to_quat_xyzw", "rt_to_transform"]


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


def rotmat_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """(3, 3) proper rotation -> (4,) float64 unit quaternion (x, y, z, w), w >= 0.

    Through :func:`binpose.rotations.conversions.rotmat_to_quat` (the one conversion).
    """
    import torch

    from binpose.rotations.conversions import rotmat_to_quat

    q = rotmat_to_quat(torch.as_tensor(np.asarray(R, dtype=np.float64), dtype=torch.float64))
    return q.numpy().astype(np.float64).reshape(4)
