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

    Central difference where both neighbours are valid, else the one-sided difference to the
    valid neighbour; undefined (0) where neither neighbour is valid.
    """
    fwd = np.zeros_like(p)
    bwd = np.zeros_like(p)
    fv = np.zeros_like(v)
    bv = np.zeros_like(v)
    if axis == 0:
        fwd[:-1] = p[1:] - p[:-1]
        fv[:-1] = v[1:] & v[:-1]
        bwd[1:] = p[1:] - p[:-1]
        bv[1:] = v[1:] & v[:-1]
    else:
        fwd[:, :-1] = p[:, 1:] - p[:, :-1]
        fv[:, :-1] = v[:, 1:] & v[:, :-1]
        bwd[:, 1:] = p[:, 1:] - p[:, :-1]
        bv[:, 1:] = v[:, 1:] & v[:, :-1]
    t = fwd * fv[..., None] + bwd * bv[..., None]  # the sum of the defined differences
    return t, fv | bv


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
    p = np.where(valid[..., None], xyz, 0.0).astype(np.float32)
    tu, ok_u = _tangent(p, valid, 1)
    tv, ok_v = _tangent(p, valid, 0)
    n = np.cross(tu, tv)
    norm = np.linalg.norm(n, axis=-1)
    defined = valid & ok_u & ok_v & (norm > 1e-6)
    n = np.where(defined[..., None], n / np.maximum(norm, 1e-12)[..., None], 0.0)
    flip = np.einsum("hwc,hwc->hw", n, p) > 0
    n[flip] *= -1.0
    return n.astype(np.float32), defined
