"""Helpers for the scans tests: small but plausible scans written with the real writer.

A uniquely named module rather than conftest.py, whose name collides across test folders.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from testkit import corners_for

from binpose.scans import write_scan


def rotation(seed: int) -> np.ndarray:
    """A proper rotation (3, 3) from a seed (QR of a Gaussian, det fixed to +1)."""
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def transform(seed: int, t=(15.0, -20.0, 1200.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation(seed)
    T[:3, 3] = t
    return T


def scan_arrays(seed: int, h: int = 6, w: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) float32 mm points around 1200 mm with a few invalid pixels; (H, W) uint8."""
    rng = np.random.default_rng(seed)
    xyz = rng.normal(size=(h, w, 3)).astype(np.float32) * np.float32(150.0)
    xyz[..., 2] += np.float32(1200.0)
    xyz[0, :2] = 0.0
    gray = rng.integers(0, 256, size=(h, w), dtype=np.uint8)
    return xyz, gray


def write_scene(
    scene_dir: Path, n: int, *, synthetic: bool = False, seed: int = 0, corners: bool = True
) -> list[Path]:
    """Write ``n`` consistent scans into a scene folder; returns the annotation paths."""
    out = []
    for i in range(n):
        T = transform(seed * 100 + i)
        xyz, gray = scan_arrays(seed * 100 + i)
        c = corners_for(T) if corners and not synthetic else None
        out.append(write_scan(scene_dir, i, xyz, gray, T, c, synthetic=synthetic))
    return out
