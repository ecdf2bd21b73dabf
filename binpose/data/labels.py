"""Training labels: the symmetry-canonical bin rotation and the translation in mm.

A rectangular bin looks the same under a 180-degree turn about its own z axis, so
``R_cam_bin`` and ``R_cam_bin @ diag(-1, -1, 1)`` are one physical pose. A regression
target must pick one of the two, always by the same rule, or the network is asked to
predict two different answers for the same picture. The rule is the bin paper's
(:func:`binpose.symmetry.canonicalize_bin_rotation`): after the det fix, if
``R[0, 1] < 0`` negate columns 0 and 1. The translation is unchanged (the bin model's
origin lies on the symmetry axis).
"""

from __future__ import annotations

import numpy as np

from binpose.errors import ScanFormatError
from binpose.scans.types import Scan
from binpose.symmetry import canonicalize_bin_rotation, det_fix
from binpose.transforms import checked_transform

__all__ = ["canonical_label", "make_label"]


def canonical_label(T_cam_bin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The canonical ``(R_cam_bin, t_cam_bin_mm)`` of a 4x4 annotation.

    Args:
        T_cam_bin: (4, 4) transform bin model -> camera (mm); a left-handed one
            (det(R) = -1) is det-fixed first (:func:`binpose.symmetry.det_fix`).

    Returns:
        ``(R, t)``: (3, 3) float64 proper rotation, canonical for the bin symmetry, and
        (3,) float64 translation in mm (camera frame).
    """
    T = checked_transform(T_cam_bin, "T_cam_bin")
    T, _ = det_fix(T)
    R = canonicalize_bin_rotation(T[:3, :3])
    return R, T[:3, 3].copy()


def make_label(scan: Scan) -> tuple[np.ndarray, np.ndarray]:
    """The training label of an annotated scan.

    Args:
        scan: a :class:`~binpose.scans.Scan` with ``T_cam_bin`` (det-fixed by
            :func:`binpose.scans.read_scan`; fixed here again if it is not).

    Returns:
        ``(R_cam_bin, t_cam_bin_mm)``: (3, 3) float64 canonical rotation and (3,) float64
        translation in mm, camera frame.

    Raises:
        ScanFormatError: the scan has no annotation, or an unusable one.
    """
    if scan.T_cam_bin is None:
        raise ScanFormatError(
            scan.path, "has no annotation (T_cam_bin): cannot make a training label"
        )
    try:
        return canonical_label(scan.T_cam_bin)
    except ValueError as exc:
        raise ScanFormatError(scan.path, f"unusable annotation: {exc}") from exc
