"""Rotation sampling and the rotation arithmetic of the benchmark (numpy, float64).

Conventions: rotation matrices act on column vectors and map object coordinates to world
coordinates (the object is turned by R about the origin). Euler angles are Blender's
``XYZ`` mode, R = Rz(γ)·Ry(β)·Rx(α) (scipy's extrinsic ``"xyz"``). Quaternions are
(x, y, z, w). Angles are radians unless a name ends in ``_deg``.

The functions are small numpy code rather than ``binpose.rotations`` calls because the
dataset generator runs on plain float64 arrays without torch, and scipy is kept out of
runtime code (it is the tests' oracle).
"""

from __future__ import annotations

import numpy as np

from binpose.transforms import geodesic_deg as _geodesic

__all__ = [
    "euler_xyz_to_rotmat",
    "fibonacci_sphere",
    "geodesic_deg",
    "nearest_rotation_deg",
    "rotmat_to_unitquat",
    "rotvec_to_rotmat",
    "sample_euler_xyz",
    "sample_haar",
    "shortest_arc_rotmat",
]


def _check_last(x: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.shape[x.ndim - len(shape) :] != shape:
        raise ValueError(
            f"{name} must have shape (..., {', '.join(map(str, shape))}), got {x.shape}"
        )
    return x


def euler_xyz_to_rotmat(angles: np.ndarray) -> np.ndarray:
    """Blender ``XYZ`` Euler angles to rotation matrices.

    Args:
        angles: (..., 3) float (α, β, γ) in radians about x, y, z.

    Returns:
        (..., 3, 3) float64, R = Rz(γ)·Ry(β)·Rx(α).
    """
    a = _check_last(angles, (3,), "angles")
    ca, cb, cg = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    sa, sb, sg = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    R = np.empty((*a.shape[:-1], 3, 3))
    R[..., 0, 0] = cg * cb
    R[..., 0, 1] = cg * sb * sa - sg * ca
    R[..., 0, 2] = cg * sb * ca + sg * sa
    R[..., 1, 0] = sg * cb
    R[..., 1, 1] = sg * sb * sa + cg * ca
    R[..., 1, 2] = sg * sb * ca - cg * sa
    R[..., 2, 0] = -sb
    R[..., 2, 1] = cb * sa
    R[..., 2, 2] = cb * ca
    return R


def rotvec_to_rotmat(rotvec: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis · angle) to rotation matrices (Rodrigues).

    Args:
        rotvec: (..., 3) float, angle in radians = the norm.

    Returns:
        (..., 3, 3) float64.
    """
    v = _check_last(rotvec, (3,), "rotvec")
    theta = np.linalg.norm(v, axis=-1)[..., None, None]
    K = np.zeros((*v.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2] = -v[..., 2], v[..., 1]
    K[..., 1, 0], K[..., 1, 2] = v[..., 2], -v[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -v[..., 1], v[..., 0]
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * K + b * (K @ K)


def rotmat_to_unitquat(R: np.ndarray) -> np.ndarray:
    """Rotation matrices to unit quaternions (x, y, z, w), w ≥ 0 (Shepperd's method).

    Args:
        R: (..., 3, 3) float rotation matrices.

    Returns:
        (..., 4) float64 unit quaternions.
    """
    R = _check_last(R, (3, 3), "R")
    m = R.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    cand = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], tr], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((len(m), 4))
    # Four branches, each numerically safe where its pivot is the largest.
    for i in range(3):
        sel = k == i
        j, l = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(np.maximum(1.0 + 2.0 * m[sel, i, i] - tr[sel], 1e-300)) * 2.0
        q[sel, i] = 0.25 * s
        q[sel, j] = (m[sel, j, i] + m[sel, i, j]) / s
        q[sel, l] = (m[sel, l, i] + m[sel, i, l]) / s
        q[sel, 3] = (m[sel, l, j] - m[sel, j, l]) / s
    sel = k == 3
    s = np.sqrt(np.maximum(1.0 + tr[sel], 1e-300)) * 2.0
    q[sel, 3] = 0.25 * s
    q[sel, 0] = (m[sel, 2, 1] - m[sel, 1, 2]) / s
    q[sel, 1] = (m[sel, 0, 2] - m[sel, 2, 0]) / s
    q[sel, 2] = (m[sel, 1, 0] - m[sel, 0, 1]) / s
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(*R.shape[:-2], 4)


def geodesic_deg(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """Geodesic angle e_RE between rotations, in degrees (float64, robust everywhere).

    With M = R1ᵀ·R2: θ = atan2(‖M - Mᵀ‖_F / (2√2), (tr M - 1) / 2), exact near 0° and
    180° where ``acos`` of the trace loses precision (``rotations.md``); computed by
    :func:`binpose.transforms.geodesic_deg`.

    Args:
        R1: (..., 3, 3) rotation matrices.
        R2: (..., 3, 3) rotation matrices (broadcast against ``R1``).

    Returns:
        (...,) float64 angles in [0, 180] degrees.
    """

    R1 = _check_last(R1, (3, 3), "R1")
    R2 = _check_last(R2, (3, 3), "R2")
    return _geodesic(R2, R1)  # binpose's one implementation (the angle is symmetric)


def nearest_rotation_deg(
    queries: np.ndarray, references: np.ndarray, chunk: int = 2048
) -> tuple[np.ndarray, np.ndarray]:
    """For every query rotation, the geodesic angle to the nearest reference rotation.

    Exact nearest neighbours on SO(3): with unit quaternions, the angle between two
    rotations is 2·acos(|q1·q2|), monotone in |q1·q2|, so the largest absolute dot product
    finds the nearest (q ≡ -q handled by the absolute value). A brute-force matrix
    product is exact and, at the benchmark's sizes (1,000 × 8,000), takes milliseconds,
    so no KD-tree (and no scipy) is needed. The returned angle is recomputed from the
    matched matrices with :func:`geodesic_deg`.

    Args:
        queries: (Q, 3, 3) rotation matrices.
        references: (M, 3, 3) rotation matrices, M ≥ 1.
        chunk: queries per block (bounds memory to chunk × M floats).

    Returns:
        (Q,) float64 angles in degrees and (Q,) int64 indices into ``references``.
    """
    queries = _check_last(queries, (3, 3), "queries").reshape(-1, 3, 3)
    references = _check_last(references, (3, 3), "references").reshape(-1, 3, 3)
    if len(references) == 0:
        raise ValueError("references is empty: no nearest rotation exists")
    qq, qr = rotmat_to_unitquat(queries), rotmat_to_unitquat(references)
    idx = np.empty(len(qq), dtype=np.int64)
    for start in range(0, len(qq), chunk):
        dots = np.abs(qq[start : start + chunk] @ qr.T)
        idx[start : start + chunk] = np.argmax(dots, axis=1)
    return geodesic_deg(queries, references[idx]), idx


def shortest_arc_rotmat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation of smallest angle taking direction ``a`` to direction ``b``.

    Args:
        a: (..., 3) non-zero vectors.
        b: (..., 3) non-zero vectors (broadcast against ``a``).

    Returns:
        (..., 3, 3) float64. For opposite directions (angle 180°, axis not unique) the
        axis is the one perpendicular to ``a`` closest to the z axis (or to x).
    """
    a = _check_last(a, (3,), "a")
    b = _check_last(b, (3,), "b")
    a, b = np.broadcast_arrays(a, b)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * b, axis=-1)
    angle = np.arctan2(s, c)
    opposite = s < 1e-12
    if np.any(opposite & (c < 0)):
        ref = np.where(np.abs(a[..., 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
        perp = ref - np.sum(ref * a, axis=-1, keepdims=True) * a
        axis = np.where((opposite & (c < 0))[..., None], perp, axis)
        s = np.where(opposite & (c < 0), np.linalg.norm(axis, axis=-1), s)
    unit = axis / np.where(s < 1e-12, 1.0, s)[..., None]
    return rotvec_to_rotmat(unit * np.where(opposite & (c > 0), 0.0, angle)[..., None])


def fibonacci_sphere(n: int) -> np.ndarray:
    """The Fibonacci (golden) spiral of the reference: n nearly even points on the sphere.

    For i = 0..n-1: y = i·(2/n) - 1 + 1/n, r = sqrt(1 - y²), φ_i = i·π(3 - √5),
    point = (cos φ_i · r, y, sin φ_i · r).

    Args:
        n: number of points, ≥ 1.

    Returns:
        (n, 3) float64 unit vectors.
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    i = np.arange(n, dtype=np.float64)
    y = i * (2.0 / n) - 1.0 + 1.0 / n
    r = np.sqrt(1.0 - y * y)
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([np.cos(phi) * r, y, np.sin(phi) * r], axis=1)


def sample_euler_xyz(rng: np.random.Generator, n: int) -> np.ndarray:
    """The paper's sampler: three Euler angles uniform in [0, 2π), Blender ``XYZ``.

    Not uniform on SO(3) (it over-samples rotations near β = ±90°); the paper's datasets
    use it.

    Args:
        rng: the random generator (consumed: 3·n uniforms).
        n: number of rotations.

    Returns:
        (n, 3, 3) float64 rotation matrices.
    """
    return euler_xyz_to_rotmat(rng.uniform(0.0, 2.0 * np.pi, size=(n, 3)))


def sample_haar(rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform (Haar) rotations: normalised 4D Gaussian quaternions.

    Args:
        rng: the random generator (consumed: 4·n normals).
        n: number of rotations.

    Returns:
        (n, 3, 3) float64 rotation matrices.
    """
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    R = np.empty((n, 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R
