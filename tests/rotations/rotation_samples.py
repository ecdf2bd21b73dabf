"""Rotation samples and asserts shared by the rotation tests (fixed seeds, hard cases)."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

DTYPES = (torch.float32, torch.float64)
TOL = {torch.float32: 2e-6, torch.float64: 1e-13}
"""Orthonormality / round-trip tolerance per dtype (a few ulps of 1)."""


def special_rotations() -> np.ndarray:
    """(K, 3, 3) float64: identity, 180 deg turns, near-180, tiny angles, gimbal lock."""
    rv = []
    for axis in [*np.eye(3).tolist(), [1, 1, 0], [1, -1, 1], [0, 1, 1]]:
        a = np.asarray(axis, float) / np.linalg.norm(axis)
        for deg in (180.0, 179.9, 90.0, 1e-3, 1e-7):
            rv.append(a * np.radians(deg))
    mats = [np.eye(3), *Rotation.from_rotvec(np.asarray(rv)).as_matrix()]
    # Euler gimbal lock: beta = +-90 deg
    for beta in (90.0, -90.0):
        mats.append(Rotation.from_euler("ZYX", [30.0, beta, -40.0], degrees=True).as_matrix())
    return np.stack(mats)


def random_rotations(n: int, seed: int) -> np.ndarray:
    """(n, 3, 3) float64 uniformly random rotations (scipy, fixed seed)."""
    return Rotation.random(n, random_state=seed).as_matrix()


def assert_so3(R: torch.Tensor, tol: float) -> None:
    """Every matrix is finite, orthonormal within ``tol`` and has det +1."""
    assert torch.isfinite(R).all(), "non-finite entries"
    eye = torch.eye(3, dtype=R.dtype)
    err = (R.transpose(-1, -2) @ R - eye).abs().amax().item()
    assert err <= tol, f"not orthonormal: max |R^T R - I| = {err:.3g} > {tol:.3g}"
    det = torch.linalg.det(R.double())
    assert (det - 1).abs().max().item() <= 10 * tol, f"det not +1: {det.min()}..{det.max()}"
