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

__all__ = ["organised_normals"]


def _tangent(p: np.ndarray, v: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Tangent along image ``axis`` (0 = rows, 1 = columns) and where it is defined.

    The sum of the differences to the valid neighbours on either side: twice the central
    difference where both are valid, the one-sided difference where one is; undefined (0)
    where neither is. (Only the direction matters for the normal.)
    """
    n = p.shape[axis]
    lo = [slice(None)] * 2
    hi = [slice(None)] * 2
    lo[axis], hi[axis] = slice(0, n - 1), slice(1, n)
    lo_t, hi_t = tuple(lo), tuple(hi)
    ok = v[hi_t] & v[lo_t]  # both ends of each difference valid
    d = (p[hi_t] - p[lo_t]) * ok[..., None]
    t = np.zeros_like(p)
    t[lo_t] += d  # forward difference of each pixel
    t[hi_t] += d  # backward difference of each pixel
    defined = np.zeros_like(v)
    defined[lo_t] |= ok
    defined[hi_t] |= ok
    return t, defined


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
    p = xyz.astype(np.float32, copy=True)
    p[~valid] = 0.0
    tu, ok_u = _tangent(p, valid, 1)
    tv, ok_v = _tangent(p, valid, 0)
    # the cross product tu x tv, written out (np.cross is several times slower here)
    n = np.empty_like(p)
    n[..., 0] = tu[..., 1] * tv[..., 2] - tu[..., 2] * tv[..., 1]
    n[..., 1] = tu[..., 2] * tv[..., 0] - tu[..., 0] * tv[..., 2]
    n[..., 2] = tu[..., 0] * tv[..., 1] - tu[..., 1] * tv[..., 0]
    norm = np.sqrt((n * n).sum(axis=-1))
    defined = valid & ok_u & ok_v & (norm > 1e-6)
    towards = (n * p).sum(axis=-1) > 0  # pointing away from the camera: flip
    scale = np.where(defined, np.where(towards, -1.0, 1.0) / np.maximum(norm, 1e-12), 0.0)
    n *= scale.astype(np.float32)[..., None]
    return n, defined
