"""Conversions between rotation matrices and the representations of the paper (torch).

Naming: ``<src>_to_<dst>``. Conventions (the whole project's):

- Rotation matrices ``R`` (..., 3, 3) act on column vectors.
- Quaternions are **(x, y, z, w)** (as scipy, roma and rerun). kornia uses (w, x, y, z):
  convert with :func:`quat_xyzw_to_wxyz` / :func:`quat_wxyz_to_xyzw` at every kornia
  call (kornia silently misreads xyzw: (0, 0, 0, 1) becomes a 180 deg turn about z).
- Angles are in **radians**.
- Euler angles are the paper's ``Z(alpha) Y(beta) X(gamma)`` (eq. euler2matrix), stored
  in that order ``(alpha, beta, gamma)``: intrinsic Z-Y'-X'' (scipy/roma ``"ZYX"``).
- GS 6D is the first two **columns** of R: (R11, R21, R31, R12, R22, R32) (PyTorch3D
  uses rows).
- Stereo 5D follows the official code of Zhou et al. 2019, including its constant
  scaling :data:`STEREO_SCALE`.

Every ``*_to_rotmat`` returns a proper rotation (det +1, orthonormal to float precision)
for any finite input, including zeros, huge and tiny values (degenerate inputs get a
documented fallback). roma (xyzw, batch-agnostic, guarded SVD/eigen backward passes) does
the quaternion, rotation-vector, Euler-encode, SVD and 10D work; the Gram-Schmidt and
stereographic maps are written here because they need guards roma does not have.
"""

from __future__ import annotations

import math

import roma
import torch

from binpose.rotations._numerics import (
    any_orthogonal,
    safe_norm,
    safe_normalize,
    wrap_angle,
)

__all__ = [
    "STEREO_SCALE",
    "axisangle_to_rotmat",
    "check_rotmat",
    "euler_zyx_to_rotmat",
    "gs6d_to_rotmat",
    "matrix9d_to_rotmat",
    "quat_to_rotmat",
    "quat_to_symmat10d",
    "quat_wxyz_to_xyzw",
    "quat_xyzw_to_wxyz",
    "rotmat_to_axisangle",
    "rotmat_to_euler_zyx",
    "rotmat_to_gs6d",
    "rotmat_to_matrix9d",
    "rotmat_to_quat",
    "rotmat_to_rotvec",
    "rotmat_to_stereo5d",
    "rotvec_to_rotmat",
    "stereo5d_columns",
    "stereo5d_to_gs6d",
    "stereo5d_to_rotmat",
    "symmat10d_eigengap",
    "symmat10d_to_quat",
]

STEREO_SCALE = (math.sqrt(2.0) + 1.0, math.sqrt(2.0) + 1.0, math.sqrt(2.0))
"""The constant ``s`` of the official 5D code: the stored components are ``P(...) / s``."""


def _check(x: torch.Tensor, tail: tuple[int, ...], name: str) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() < len(tail) or tuple(x.shape[x.dim() - len(tail) :]) != tail:
        shape = "(..., " + ", ".join(map(str, tail)) + ")"
        raise ValueError(f"{name} must have shape {shape}, got {tuple(x.shape)}")
    if not x.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor, got {x.dtype}")
    return x


def _unit(i: int, like: torch.Tensor, n: int = 3) -> torch.Tensor:
    e = torch.zeros(n, dtype=like.dtype, device=like.device)
    e[i] = 1.0
    return e


# --- quaternions ---------------------------------------------------------------------


def quat_xyzw_to_wxyz(q: torch.Tensor) -> torch.Tensor:
    """Reorder (..., 4) quaternions from (x, y, z, w) to kornia's (w, x, y, z)."""
    return roma.quat_xyzw_to_wxyz(_check(q, (4,), "q"))


def quat_wxyz_to_xyzw(q: torch.Tensor) -> torch.Tensor:
    """Reorder (..., 4) quaternions from kornia's (w, x, y, z) to (x, y, z, w)."""
    return roma.quat_wxyz_to_xyzw(_check(q, (4,), "q"))


def quat_to_rotmat(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of (..., 4) quaternions (x, y, z, w) of any non-zero length.

    The quaternion is normalised first (the zero vector decodes to the identity).

    Args:
        q: (..., 4) quaternions, xyzw, any finite values.

    Returns:
        (..., 3, 3) rotations; ``q`` and ``-q`` give the same matrix.
    """
    _check(q, (4,), "q")
    q = safe_normalize(q, _unit(3, q, 4))
    return roma.unitquat_to_rotmat(q)


def rotmat_to_quat(R: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (x, y, z, w) of (..., 3, 3) rotations, sign-canonical: w >= 0.

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (..., 4) unit quaternions with ``w >= 0`` (for a 180 deg turn, ``w = 0`` and the
        sign is the one of roma's Markley-Shepperd method).
    """
    q = roma.rotmat_to_unitquat(_check(R, (3, 3), "R"))
    return torch.where(q[..., 3:] < 0, -q, q)


# --- rotation vector and axis-angle --------------------------------------------------


def rotvec_to_rotmat(rotvec: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of (..., 3) rotation vectors (axis times angle in radians).

    Rodrigues' formula (roma), with the first-order form below ``sqrt(eps)`` (exact to
    float precision there) and a modulo-2 pi reduction of huge angles.

    Args:
        rotvec: (..., 3) rotation vectors, radians, any finite values.

    Returns:
        (..., 3, 3) rotations.
    """
    _check(rotvec, (3,), "rotvec")
    theta = safe_norm(rotvec, keepdim=True)
    axis = safe_normalize(rotvec, _unit(2, rotvec))
    rotvec = torch.where(theta > 1e4, axis * wrap_angle(theta), rotvec)
    eps = math.sqrt(torch.finfo(rotvec.dtype).eps)
    return roma.rotvec_to_rotmat(rotvec, epsilon=eps)


def rotmat_to_rotvec(R: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (..., 3) of (..., 3, 3) rotations, norm (the angle) in [0, pi]."""
    return roma.rotmat_to_rotvec(_check(R, (3, 3), "R"))


def axisangle_to_rotmat(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of an axis (any non-zero length) and an angle (radians).

    Args:
        axis: (..., 3) axis directions, normalised here (the zero vector means ``e_z``).
        angle: (...) angles in radians, any real value (2 pi-periodic; negative angles
            turn the other way).

    Returns:
        (..., 3, 3) rotations.
    """
    _check(axis, (3,), "axis")
    if angle.shape != axis.shape[:-1]:
        raise ValueError(f"angle must have shape {tuple(axis.shape[:-1])}, got {angle.shape}")
    u = safe_normalize(axis, _unit(2, axis))
    return rotvec_to_rotmat(u * wrap_angle(angle)[..., None])


def rotmat_to_axisangle(R: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit axis (..., 3) and angle (...) in [0, pi] radians of (..., 3, 3) rotations.

    The identity has no axis; ``e_z`` is returned for it. At 180 deg ``u`` and ``-u``
    describe the same rotation (roma's choice is returned).
    """
    rotvec = rotmat_to_rotvec(R)
    return safe_normalize(rotvec, _unit(2, rotvec)), safe_norm(rotvec)


# --- Euler angles --------------------------------------------------------------------


def euler_zyx_to_rotmat(angles: torch.Tensor) -> torch.Tensor:
    """The paper's ``Z(alpha) Y(beta) X(gamma)`` (eq. euler2matrix) for (..., 3) angles.

    Args:
        angles: (..., 3) ``(alpha, beta, gamma)`` in radians (about z, y, x), any values.

    Returns:
        (..., 3, 3) ``Rz(alpha) @ Ry(beta) @ Rx(gamma)`` (= scipy ``from_euler("ZYX")``).
    """
    _check(angles, (3,), "angles")
    a, b, g = wrap_angle(angles).unbind(-1)
    ca, sa, cb, sb, cg, sg = a.cos(), a.sin(), b.cos(), b.sin(), g.cos(), g.sin()
    rows = (
        (ca * cb, ca * sb * sg - cg * sa, sa * sg + ca * cg * sb),
        (cb * sa, ca * cg + sa * sb * sg, cg * sa * sb - ca * sg),
        (-sb, cb * sg, cb * cg),
    )
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def rotmat_to_euler_zyx(R: torch.Tensor) -> torch.Tensor:
    """``(alpha, beta, gamma)`` (..., 3) radians with ``R = Rz(alpha) Ry(beta) Rx(gamma)``.

    Ranges: alpha, gamma in [-pi, pi], beta in [-pi/2, pi/2]. At gimbal lock
    (beta = +-pi/2) gamma is set to 0 (roma's rule).
    """
    return roma.rotmat_to_euler("ZYX", _check(R, (3, 3), "R"))


# --- Gram-Schmidt 6D -----------------------------------------------------------------


def rotmat_to_gs6d(R: torch.Tensor) -> torch.Tensor:
    """The first two columns (..., 6) = (R11, R21, R31, R12, R22, R32) of (..., 3, 3) R."""
    _check(R, (3, 3), "R")
    return torch.cat((R[..., :, 0], R[..., :, 1]), dim=-1)


def _gram_schmidt(a1: torch.Tensor, a2: torch.Tensor) -> torch.Tensor:
    """Guarded Gram-Schmidt of two (..., 3) vectors into (..., 3, 3) columns [b1 b2 b3].

    b1 = N(a1) (``e_x`` for a1 = 0); b2 = N(a2 - <b1, a2> b1), projected twice so that it
    is orthogonal to b1 to float precision; when a2 is zero or parallel to a1 within
    ``sqrt(eps)`` (no defined direction) b2 is :func:`any_orthogonal` (b1); b3 = b1 x b2.
    """
    b1 = safe_normalize(a1, _unit(0, a1))
    fallback = any_orthogonal(b1)
    a2 = safe_normalize(a2, fallback)
    r = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    rn = torch.linalg.vector_norm(r, dim=-1, keepdim=True)
    ok = ~(rn <= math.sqrt(torch.finfo(r.dtype).eps))  # NaN propagates
    r = torch.where(ok, r / torch.where(ok, rn, torch.ones_like(rn)), fallback)
    r = r - (b1 * r).sum(-1, keepdim=True) * b1  # second pass ("twice is enough")
    b2 = r / torch.linalg.vector_norm(r, dim=-1, keepdim=True)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-1)


def gs6d_to_rotmat(x: torch.Tensor) -> torch.Tensor:
    """The paper's f_GS (eq. fGS): (..., 6) two column vectors -> (..., 3, 3) rotations.

    Equal to ``roma.special_gramschmidt`` on well-posed input; unlike it, degenerate
    input (a zero or parallel pair) decodes to a rotation instead of NaN.

    Args:
        x: (..., 6) ``(a1, a2)``, the unnormalised first and second columns.

    Returns:
        (..., 3, 3) rotations whose first column is ``N(a1)``.
    """
    _check(x, (6,), "x")
    return _gram_schmidt(x[..., :3], x[..., 3:])


# --- stereographic 5D ----------------------------------------------------------------


def rotmat_to_stereo5d(R: torch.Tensor) -> torch.Tensor:
    """The 5D stereographic encoding (..., 5) of (..., 3, 3) rotations (official code).

    ``(R11, R21, P(R31, R12, R22, R32) / s)`` where ``P(u) = (v2, v3, v4) / (1 - v1)``
    with ``v = u / ||u||`` (pole on the first coordinate) and ``s`` = :data:`STEREO_SCALE`.
    On SO(3) ``||u|| >= 1`` and ``v1 <= 1/sqrt(2)``: no singularity.
    """
    _check(R, (3, 3), "R")
    u = torch.stack((R[..., 2, 0], R[..., 0, 1], R[..., 1, 1], R[..., 2, 1]), dim=-1)
    v = u / torch.linalg.vector_norm(u, dim=-1, keepdim=True)
    p = v[..., 1:] / (1.0 - v[..., :1])
    s = torch.tensor(STEREO_SCALE, dtype=R.dtype, device=R.device)
    return torch.cat((R[..., :2, 0], p / s), dim=-1)


def stereo5d_to_gs6d(x: torch.Tensor, min_norm: float = 1e-6) -> torch.Tensor:
    """The official 5D -> 6D map (before Gram-Schmidt): (..., 5) -> (..., 6).

    ``u = Q(s * x[2:5])`` with ``Q(b) = ((||b||^2 - 1) / 2, b) / ||b||``; the columns are
    ``(x1, x2, u1)`` and ``(u2, u3, u4)`` (the second one has unit norm). For the encoding
    of a rotation this returns exactly its first two columns. ``||b||`` is clamped to
    ``min_norm`` (b = 0 is the pole, never the encoding of a rotation) so values and
    gradients stay finite.

    Used by the L2+L2 loss (config 16), which compares these columns with the target's.
    """
    _check(x, (5,), "x")
    s = torch.tensor(STEREO_SCALE, dtype=x.dtype, device=x.device)
    b = x[..., 2:] * s
    n = safe_norm(b, keepdim=True).clamp_min(min_norm)
    u1 = (n - 1.0 / n) / 2.0  # = (||b||^2 - 1) / (2 ||b||)
    return torch.cat((x[..., :2], u1, b / n), dim=-1)


def stereo5d_columns(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Positive multiples of the two (..., 3) columns of :func:`stereo5d_to_gs6d`.

    Column 1 is scaled by ``min(||b||, 1)`` and column 2 by ``||b||``, which removes every
    division by ``||b||``: finite for all finite ``x``, and directions (hence the
    Gram-Schmidt result and vector angles) unchanged.
    """
    _check(x, (5,), "x")
    s = torch.tensor(STEREO_SCALE, dtype=x.dtype, device=x.device)
    b = x[..., 2:] * s
    n = safe_norm(b, keepdim=True)
    small = n < 1.0
    n_lo = torch.where(small, n, torch.zeros_like(n))
    n_hi = torch.where(small, torch.ones_like(n), n)
    col1_small = torch.cat((x[..., :2] * n_lo, (n_lo * n_lo - 1.0) / 2.0), dim=-1)
    col1_big = torch.cat((x[..., :2], (n_hi - 1.0 / n_hi) / 2.0), dim=-1)
    return torch.where(small, col1_small, col1_big), b


def stereo5d_to_rotmat(x: torch.Tensor) -> torch.Tensor:
    """The paper's f_P (eq. fP): (..., 5) -> (..., 3, 3) rotations.

    ``f_GS`` of the two columns of :func:`stereo5d_to_gs6d`, computed from the
    division-free multiples of :func:`stereo5d_columns` (same rotation).
    """
    col1, col2 = stereo5d_columns(x)
    return _gram_schmidt(col1, col2)


# --- SVD 9D and symmetric 10D (beyond the paper) -------------------------------------


def rotmat_to_matrix9d(R: torch.Tensor) -> torch.Tensor:
    """Row-major (..., 9) flattening of (..., 3, 3) matrices (the SVD-9D target)."""
    _check(R, (3, 3), "R")
    return R.reshape(*R.shape[:-2], 9)


def matrix9d_to_rotmat(x: torch.Tensor) -> torch.Tensor:
    """Nearest rotation to a row-major (..., 9) matrix (Levinson et al. 2020, SVD 9D).

    ``U diag(1, 1, det(U V^T)) V^T`` via ``roma.special_procrustes``, whose backward pass
    is damped at repeated singular values (plain ``torch.linalg.svd`` gives NaN there, e.g.
    at M = I).

    Args:
        x: (..., 9) the matrix M row by row.

    Returns:
        (..., 3, 3) rotations; M = 0 gives some rotation (the problem has no unique answer).
    """
    _check(x, (9,), "x")
    return roma.special_procrustes(x.reshape(*x.shape[:-1], 3, 3))


def _symmat(x: torch.Tensor) -> torch.Tensor:
    """(..., 10) -> symmetric (..., 4, 4), roma's order x00 x10 x20 x30 x11 x21 x31 x22 x32 x33."""
    x00, x10, x20, x30, x11, x21, x31, x22, x32, x33 = x.unbind(-1)
    rows = ((x00, x10, x20, x30), (x10, x11, x21, x31), (x20, x21, x22, x32), (x30, x31, x32, x33))
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def symmat10d_to_quat(x: torch.Tensor) -> torch.Tensor:
    """Unit quaternion (x, y, z, w) of a 10D symmetric-matrix vector (Peretroukhin 2020).

    The eigenvector of the smallest eigenvalue of the symmetric 4x4 matrix A filled from
    ``x`` (roma's order x00, x10, x20, x30, x11, x21, x31, x22, x32, x33; index 3 is w),
    via ``roma.symmatrixvec_to_unitquat`` (closed form, damped backward at repeated
    eigenvalues, where ``eigh`` gives NaN).

    Args:
        x: (..., 10) vectors.

    Returns:
        (..., 4) unit quaternions (sign arbitrary).
    """
    _check(x, (10,), "x")
    return roma.symmatrixvec_to_unitquat(x)


def quat_to_symmat10d(q: torch.Tensor) -> torch.Tensor:
    """A 10D vector whose matrix ``A = I - q q^T`` has ``q`` as smallest eigenvector.

    Args:
        q: (..., 4) unit quaternions (x, y, z, w).

    Returns:
        (..., 10) in roma's order; eigenvalues of A are (0, 1, 1, 1), the gap is 1.
    """
    _check(q, (4,), "q")
    A = torch.eye(4, dtype=q.dtype, device=q.device) - q[..., :, None] * q[..., None, :]
    i = [0, 1, 2, 3, 1, 2, 3, 2, 3, 3]
    j = [0, 0, 0, 0, 1, 1, 1, 2, 2, 3]
    return A[..., i, j]


def symmat10d_eigengap(x: torch.Tensor) -> torch.Tensor:
    """The gap between the two smallest eigenvalues of the 10D vector's matrix A.

    Peretroukhin et al. use the eigenvalues of A as a measure of certainty: a large gap
    means a well-defined smallest eigenvector (quaternion). Computed in float64.

    Args:
        x: (..., 10) vectors.

    Returns:
        (...) gaps >= 0, same dtype as ``x``.
    """
    _check(x, (10,), "x")
    lam = torch.linalg.eigvalsh(_symmat(x.double()))
    return (lam[..., 1] - lam[..., 0]).to(x.dtype)


def check_rotmat(R: torch.Tensor, name: str = "R") -> torch.Tensor:
    """Validate a (..., 3, 3) floating-point tensor (shape and dtype only) and return it."""
    return _check(R, (3, 3), name)
