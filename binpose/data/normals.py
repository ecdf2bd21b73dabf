"""Surface normals of an organised point cloud, for the network's normal channels.

A structured scan is an organised cloud: pixel ``(v, u)`` holds the camera-frame point seen
along that pixel's ray, so the surface's tangents are the differences to the neighbouring
pixels and the normal is their cross product — no neighbour search, no calibration. The real
bin dataset ships such normals as ``scan_NNN_normals.exr``; binpose computes its own from the
points the network sees (after the validity-aware resize and after augmentation), so the
normals always agree with the XYZ channels they sit beside.
"""

from __future__ import annotations

import numpy as np

__all__ = ["organised_normals", "organised_normals_chw"]


def _tangent(p: np.ndarray, v: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Tangent along image ``axis`` (0 = rows, 1 = columns) and where it is defined.

    Args:
        p: (3, H, W) float32 points, channel-first, 0 where invalid.
        v: (H, W) bool validity.
        axis: the image axis of the differences.

    Returns:
        (3, H, W) the sum of the differences to the valid neighbours on either side (twice
        the central difference where both are valid, the one-sided difference where one
        is, 0 where neither: only the direction matters for the normal), and (H, W) bool,
        where it is defined.
    """
    n = v.shape[axis]
    lo: list[slice] = [slice(None), slice(None)]
    hi: list[slice] = [slice(None), slice(None)]
    lo[axis], hi[axis] = slice(0, n - 1), slice(1, n)
    lo_v, hi_v = tuple(lo), tuple(hi)
    lo_p, hi_p = (slice(None), *lo), (slice(None), *hi)
    ok = v[hi_v] & v[lo_v]  # both ends of each difference valid
    d = p[hi_p] - p[lo_p]
    d *= ok
    t = np.zeros_like(p)
    t[lo_p] += d  # forward difference of each pixel
    t[hi_p] += d  # backward difference of each pixel
    defined = np.zeros_like(v)
    defined[lo_v] |= ok
    defined[hi_v] |= ok
    return t, defined


def organised_normals_chw(xyz_chw: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`organised_normals` on channel-first points (the network's layout, faster).

    Args:
        xyz_chw: (3, H, W) camera-frame points, mm (any value where invalid).
        valid: (H, W) bool.

    Returns:
        ``(normals (3, H, W) float32, defined (H, W) bool)``, as :func:`organised_normals`.
    """
    valid = np.asarray(valid, bool)
    p = np.array(xyz_chw, dtype=np.float32, copy=True)
    if p.ndim != 3 or p.shape[0] != 3 or p.shape[1:] != valid.shape:
        raise ValueError(
            f"xyz_chw must be (3, H, W) and valid (H, W), got {p.shape} and {valid.shape}"
        )
    p *= valid
    (ux, uy, uz), ok_u = _tangent(p, valid, 1)
    (vx, vy, vz), ok_v = _tangent(p, valid, 0)
    # the cross product u x v, per component plane (contiguous 2-D arithmetic)
    n = np.empty_like(p)
    np.subtract(uy * vz, uz * vy, out=n[0])
    np.subtract(uz * vx, ux * vz, out=n[1])
    np.subtract(ux * vy, uy * vx, out=n[2])
    norm = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    defined = valid & ok_u & ok_v & (norm > 1e-6)
    away = (n[0] * p[0] + n[1] * p[1] + n[2] * p[2]) > 0  # pointing away from the camera
    scale = np.where(defined, np.where(away, -1.0, 1.0) / np.maximum(norm, 1e-12), 0.0)
    n *= scale.astype(np.float32)
    return n, defined


def organised_normals(xyz: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit surface normals per pixel of an organised cloud, facing the camera.

    Args:
        xyz: (H, W, 3) camera-frame points, mm (any value where invalid).
        valid: (H, W) bool.

    Returns:
        ``(normals, defined)``: (H, W, 3) float32 unit normals in the camera frame, oriented
        so that ``n · p < 0`` (towards the camera at the origin), 0 where undefined; and
        (H, W) bool, True where the pixel is valid and both tangents exist and are not
        parallel.

    Example:
        >>> import numpy as np
        >>> u, v = np.meshgrid(np.arange(4.0), np.arange(3.0))
        >>> plane = np.stack([u, v, np.full_like(u, 1000.0)], -1)  # z = 1000 mm facing the camera
        >>> n, ok = organised_normals(plane, np.ones((3, 4), bool))
        >>> bool(ok.all()), n[1, 1].round(3).tolist() == [0.0, 0.0, -1.0]
        (True, True)
    """
    xyz = np.asarray(xyz)
    valid = np.asarray(valid, bool)
    if xyz.ndim != 3 or xyz.shape[2] != 3 or xyz.shape[:2] != valid.shape:
        raise ValueError(
            f"xyz must be (H, W, 3) and valid (H, W), got {xyz.shape} and {valid.shape}"
        )
    n, defined = organised_normals_chw(np.moveaxis(xyz, -1, 0), valid)
    return np.ascontiguousarray(np.moveaxis(n, 0, -1)), defined
