"""binpose's one SE(3) vocabulary: rigid transforms as 4x4 homogeneous matrices (numpy,
float64), rotations as 3x3 matrices.

``T_a_b`` maps frame b to frame a (e.g. ``T_cam_bin``: bin-model coordinates to camera
coordinates); translations in mm; angles in degrees where an angle is returned.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "apply",
    "checked_transform",
    "compose",
    "geodesic_deg",
    "invert",
    "orthonormalize",
    "rot_z",
    "rotmat_to_quat_xyzw",
    "rt_to_transform",
    "with_rotation",
]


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


def invert(T: np.ndarray) -> np.ndarray:
    """(4, 4) the inverse of a rigid transform: ``[[R^T, -R^T t], [0, 1]]``.

    Args:
        T: (4, 4) rigid transform ``T_a_b`` (b -> a), translation in mm.

    Returns:
        (4, 4) float64 ``T_b_a``.
    """
    T = np.asarray(T, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    return rt_to_transform(R.T, -R.T @ t)


def compose(*transforms: np.ndarray) -> np.ndarray:
    """(4, 4) the product ``T1 @ T2 @ ...`` of rigid transforms (applied right to left)."""
    out = np.eye(4)
    for T in transforms:
        out = out @ np.asarray(T, dtype=np.float64)
    return out


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) float64 points mapped by a rigid transform: ``R p + t`` for each row.

    Args:
        T: (4, 4) ``T_a_b`` (b -> a), mm.
        points: (N, 3) points in frame b, mm.
    """
    T = np.asarray(T, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) float64 the nearest proper rotations (SVD, determinant +1).

    Args:
        R: (..., 3, 3) matrices close to rotations (a network's output, round-off).
    """
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def checked_transform(T: np.ndarray, name: str = "T") -> np.ndarray:
    """``T`` as a (4, 4) float64 array, checked: finite and of that shape.

    Raises:
        ValueError: ``{name} must be a finite (4, 4) transform``, with the shape given.
    """
    out = np.asarray(T, dtype=np.float64)
    if out.shape != (4, 4) or not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be a finite (4, 4) transform, got shape {out.shape}")
    return out


def with_rotation(T: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(4, 4) ``T`` with its rotation replaced by ``R`` (3, 3), the translation kept."""
    out = np.array(T, dtype=np.float64)
    out[:3, :3] = R
    return out


def geodesic_deg(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """(...) the geodesic angle between rotations, degrees (atan2: exact near 0 and 180).

    Args:
        R_a, R_b: (..., 3, 3) rotations (broadcast against each other).
    """
    M = np.swapaxes(np.asarray(R_b, dtype=np.float64), -1, -2) @ np.asarray(R_a, np.float64)
    skew = np.stack(
        (M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]),
        axis=-1,
    )
    sin = np.linalg.norm(skew, axis=-1) / 2.0
    cos = (np.trace(M, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arctan2(sin, cos))


def rot_z(angle_rad: float) -> np.ndarray:
    """(3, 3) the rotation by ``angle_rad`` about z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
