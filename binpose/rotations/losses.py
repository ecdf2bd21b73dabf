"""Loss primitives of the paper (torch), each finite in value and gradient everywhere.

Units: angles are **radians** (``e_RE``, ``e_TE``); ``l2`` is in the units of the
representation (radians for angle components, unitless for vector components). All
functions reduce only the trailing element axes and return one value per sample (...);
batch means are taken by :class:`binpose.rotations.configs.RotationConfig`.

- ``e_RE`` (eq. angle_rotmat) is the geodesic angle. The paper writes it as
  ``acos((tr(R^T R_hat) - 1) / 2)``; that form has infinite derivatives at 0 and pi,
  and clamping biases small errors. Here, with ``M = R^T R_hat``,
  ``theta = atan2(||M - M^T||_F / (2 sqrt 2), (tr M - 1) / 2)``: the same value, exact
  near 0 and pi, gradient magnitude ~1 there (0 exactly at 0 and pi, where the angle
  has a kink).
- ``e_TE`` (eq. vector_angle) is ``atan2(||u x v||, u . v)`` instead of ``acos``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from binpose.rotations._numerics import rescale, safe_atan2, safe_norm
from binpose.rotations.conversions import check_rotmat
from binpose.symmetry import SYMMETRY_LOSSES

__all__ = [
    "chordal_sq",
    "cross_entropy",
    "geodesic_angle",
    "l2",
    "symmetric_loss_per_sample",
    "vector_angle",
]


def geodesic_angle(R_pred: torch.Tensor, R_gt: torch.Tensor) -> torch.Tensor:
    """The geodesic rotation error e_RE in radians, robust atan2 form.

    Args:
        R_pred: (..., 3, 3) rotations.
        R_gt: (..., 3, 3) rotations (broadcastable with ``R_pred``).

    Returns:
        (...) angles in [0, pi] radians; bi-invariant; finite gradient everywhere.
    """
    check_rotmat(R_pred, "R_pred")
    check_rotmat(R_gt, "R_gt")
    M = R_gt.transpose(-1, -2) @ R_pred
    skew = torch.stack(
        (M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]),
        dim=-1,
    )
    sin = safe_norm(skew) / 2.0  # ||M - M^T||_F = sqrt(2) ||skew||
    cos = (M.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0
    return safe_atan2(sin, cos)


def vector_angle(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """The angle e_TE between vectors of any length, ``atan2(||u x v||, u . v)``, radians.

    Both vectors are first divided by their largest absolute component, so huge and tiny
    vectors give exact angles. A zero vector (largest component below ``tiny / eps``,
    ~1e-31 in float32) has no direction: the angle is then pi/2 (the mean angle to a
    random direction) with zero gradient, so shrinking the output to zero never lowers
    the loss.

    Args:
        u: (..., 3) vectors.
        v: (..., 3) vectors (broadcastable with ``u``).

    Returns:
        (...) angles in [0, pi] radians.
    """
    if u.shape[-1] != 3 or v.shape[-1] != 3:
        raise ValueError(f"vector_angle needs (..., 3) vectors, got {u.shape} and {v.shape}")
    u, v = torch.broadcast_tensors(rescale(u), rescale(v))  # the angle is scale-invariant
    cross = torch.linalg.cross(u, v, dim=-1)
    return safe_atan2(safe_norm(cross), (u * v).sum(-1), undefined=math.pi / 2)


def l2(y: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The squared Euclidean distance ``||y - target||^2`` over the last axis (eq. l2).

    Args:
        y: (..., D) predictions.
        target: (..., D) targets (broadcastable).

    Returns:
        (...) squared distances, in the squared units of the inputs.
    """
    if y.shape[-1] != target.shape[-1]:
        raise ValueError(f"l2 needs equal last sizes, got {tuple(y.shape)} and {target.shape}")
    return ((y - target) ** 2).sum(-1)


def cross_entropy(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Softmax cross-entropy (eq. CE) per sample, in nats.

    Args:
        logits: (..., C) unnormalised scores.
        target: (...) integer class indices in [0, C), or (..., C) class probabilities
            (e.g. a one-hot target from a binned ``encode``).

    Returns:
        (...) losses.
    """
    C = logits.shape[-1]
    flat = logits.reshape(-1, C)
    if target.is_floating_point():
        if target.shape != logits.shape:
            raise ValueError(
                f"probability targets must match logits {tuple(logits.shape)}, got {target.shape}"
            )
        out = F.cross_entropy(flat, target.reshape(-1, C).to(flat.dtype), reduction="none")
    else:
        if target.shape != logits.shape[:-1]:
            raise ValueError(
                f"class targets must have shape {tuple(logits.shape[:-1])}, got {target.shape}"
            )
        out = F.cross_entropy(flat, target.reshape(-1).long(), reduction="none")
    return out.reshape(logits.shape[:-1])


def chordal_sq(R_pred: torch.Tensor, R_gt: torch.Tensor) -> torch.Tensor:
    """The squared chordal distance ``||R_pred - R_gt||_F^2`` (= 8 sin^2(theta/2)).

    Args:
        R_pred: (..., 3, 3) matrices.
        R_gt: (..., 3, 3) matrices (broadcastable).

    Returns:
        (...) squared Frobenius distances (unitless, in [0, 8] for rotations).
    """
    check_rotmat(R_pred, "R_pred")
    check_rotmat(R_gt, "R_gt")
    return ((R_pred - R_gt) ** 2).sum((-1, -2))


def symmetric_loss_per_sample(
    config: Any, raw: torch.Tensor, R: torch.Tensor, symmetry: Any, mode: str = "canonical"
) -> torch.Tensor:
    """Each sample's rotation loss of a head, symmetry-aware.

    Args:
        config: the ``RotationConfig`` (its ``loss_per_sample``).
        raw: (B, dim) float32 head outputs.
        R: (B, 3, 3) float32 canonical ``R_cam_obj`` labels.
        symmetry: the ``SymmetryGroup`` (elements ``S_k`` act on the right).
        mode: ``"canonical"`` (the loss against ``R``) or ``"min"`` (per sample, the
            smallest loss over ``R @ S_k``).

    Returns:
        (B,) losses.
    """
    if mode not in SYMMETRY_LOSSES:
        raise ValueError(f"mode must be one of {SYMMETRY_LOSSES}, got {mode!r}")
    if mode == "canonical" or len(symmetry) == 1:
        return config.loss_per_sample(raw, R)
    S = torch.as_tensor(np.array(symmetry.elements), dtype=R.dtype, device=R.device)  # (K, 3, 3)
    targets = torch.einsum("bij,kjl->kbil", R, S)  # (K, B, 3, 3)
    K = targets.shape[0]
    raw_k = raw.unsqueeze(0).expand(K, *raw.shape)
    per = config.loss_per_sample(raw_k, targets)  # (K, B)
    return per.min(dim=0).values
