"""Guarded tensor primitives: norms, normalisation and angles that never produce NaN.

The plain formulas fail in ways that matter for training:

- ``torch.linalg.vector_norm`` overflows to ``inf`` for float32 components above ~1e19
  and underflows to 0 below ~1e-19, so ``x / ||x||`` turns huge or tiny network outputs
  into NaN or zero. Here the vector is first divided by its largest absolute component
  (a constant for autograd), which keeps the result exact for every finite input whose
  largest component exceeds ``tiny / eps`` (~1e-31 in float32); smaller vectors count as
  zero, because the derivative of ``x / ||x||`` (~1 / ||x||) would overflow.
- ``x / ||x||`` at ``x = 0`` is 0/0; ``sqrt(sum(x**2))`` has an infinite derivative at 0.
  Every division here sits behind the "double where" pattern, so the unused branch
  never sees 0/0 in the forward or the backward pass.
- ``atan2(0, 0)`` is undefined; :func:`safe_atan2` returns a documented value there.

Internal to :mod:`binpose.rotations` (like ``roma.internal``); shapes use ``...`` for any
number of leading batch dimensions. Inputs are assumed finite: a NaN in stays a NaN out,
so that a diverged network is seen rather than silently masked.
"""

from __future__ import annotations

import math

import torch

__all__ = [
    "any_orthogonal",
    "rescale",
    "safe_atan2",
    "safe_norm",
    "safe_normalize",
    "wrap_angle",
]


def _scale(x: torch.Tensor, dim: int, floor: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Largest absolute component along ``dim`` (detached, keepdim) and whether it is > floor."""
    m = x.detach().abs().amax(dim=dim, keepdim=True)
    ok = ~(m <= floor)  # NaN counts as "ok": it propagates instead of becoming the fallback
    return torch.where(ok, m, torch.ones_like(m)), ok


def rescale(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """``x`` divided by its largest absolute component along ``dim`` (a detached constant).

    For scale-invariant quantities (directions, angles between vectors): the result has
    components in [-1, 1], so products and squares neither overflow nor underflow.
    Vectors whose largest component is below ``tiny / eps`` (see :func:`safe_normalize`)
    become exactly zero.

    Args:
        x: (..., D, ...) tensor.
        dim: the axis whose largest component becomes +-1.

    Returns:
        Tensor of the shape of ``x``.
    """
    fi = torch.finfo(x.dtype)
    m, ok = _scale(x, dim, floor=fi.tiny / fi.eps)
    return torch.where(ok, x / m, torch.zeros_like(x))


def safe_norm(x: torch.Tensor, dim: int = -1, keepdim: bool = False) -> torch.Tensor:
    """Euclidean norm along ``dim``, exact for all finite inputs, gradient 0 at ``x = 0``.

    Args:
        x: (..., D, ...) tensor.
        dim: the axis reduced.
        keepdim: keep ``dim`` with size 1.

    Returns:
        The norms, same dtype as ``x``; no overflow for huge and no underflow for tiny
        (even subnormal) components.
    """
    m, ok = _scale(x, dim)
    n = torch.linalg.vector_norm(x / m, dim=dim, keepdim=True) * m
    n = torch.where(ok, n, torch.zeros_like(n))
    return n if keepdim else n.squeeze(dim)


def safe_normalize(x: torch.Tensor, fallback: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """``x / ||x||`` along ``dim``, or ``fallback`` where ``x`` is (numerically) zero.

    "Zero" means a largest component below ``tiny / eps`` (about 1e-31 in float32,
    1e-292 in float64): below it the true derivative, ``~1 / ||x||``, would overflow.

    Args:
        x: (..., D) tensor (any finite values, including huge and subnormal ones).
        fallback: unit vector(s) broadcastable to ``x``, used where ``x`` is zero.
        dim: the axis normalised.

    Returns:
        (..., D) unit vectors. The gradient is that of ``x / ||x||`` (zero in the
        fallback rows).
    """
    fi = torch.finfo(x.dtype)
    m, ok = _scale(x, dim, floor=fi.tiny / fi.eps)
    y = x / m  # the largest component is now +-1, so the norm lies in [1, sqrt(D)]
    n = torch.linalg.vector_norm(y, dim=dim, keepdim=True)
    n = torch.where(ok, n, torch.ones_like(n))
    return torch.where(ok, y / n, fallback.to(dtype=x.dtype, device=x.device))


def safe_atan2(y: torch.Tensor, x: torch.Tensor, undefined: float = 0.0) -> torch.Tensor:
    """``atan2(y, x)`` in radians, with value ``undefined`` and zero gradient at (0, 0).

    Args:
        y: (...) tensor.
        x: (...) tensor, broadcastable with ``y``.
        undefined: the value returned where ``x`` and ``y`` are both (numerically) zero,
            i.e. where ``x**2 + y**2`` underflows below the smallest normal number.

    Returns:
        (...) angles in (-pi, pi]; the gradient is finite everywhere.
    """
    r2 = x * x + y * y
    ok = ~(r2 <= torch.finfo(r2.dtype).tiny)  # NaN propagates
    x_safe = torch.where(ok, x, torch.ones_like(x))
    y_safe = torch.where(ok, y, torch.zeros_like(y))
    return torch.where(ok, torch.atan2(y_safe, x_safe), torch.full_like(r2, undefined))


def any_orthogonal(u: torch.Tensor) -> torch.Tensor:
    """A unit vector orthogonal to each unit vector ``u``, chosen deterministically.

    The basis axis least aligned with ``u`` (smallest ``|u_i|``, the first on ties) minus
    its projection on ``u``, normalised; for ``u = e_x`` this is ``e_y``.

    Args:
        u: (..., 3) unit vectors.

    Returns:
        (..., 3) unit vectors ``v`` with ``u . v = 0``.
    """
    idx = u.detach().abs().argmin(dim=-1, keepdim=True)
    e = torch.zeros_like(u).scatter_(-1, idx, 1.0)
    v = e - torch.gather(u, -1, idx) * u  # norm sqrt(1 - u_i^2) >= sqrt(2/3)
    return v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)


def wrap_angle(theta: torch.Tensor, limit: float = 1e4) -> torch.Tensor:
    """Reduce angles with ``|theta| > limit`` (radians) modulo 2 pi; others unchanged.

    Rotations are 2 pi-periodic in their angle, so this changes no decoded rotation; it
    only keeps ``sin``/``cos`` and the norms of rotation vectors finite and accurate for
    huge network outputs.

    Args:
        theta: (...) angles in radians.
        limit: magnitude above which the reduction is applied.

    Returns:
        (...) angles, same dtype.
    """
    big = theta.abs() > limit
    return torch.where(big, torch.remainder(theta, 2.0 * math.pi), theta)
