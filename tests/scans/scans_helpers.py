"""Helpers for the scans tests: small but plausible scans written with the real writer.

A uniquely named module rather than conftest.py, whose name collides across test folders.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from binpose.scans import write_scan
from binpose.scans.stl import box_corners

GREY_BOX = (np.array([-300.0, -200.0, -42.0]), np.array([300.0, 200.0, 68.0]))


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


def corners_for(T: np.ndarray, bounds=GREY_BOX) -> np.ndarray:
    """(8, 3) camera-frame corners of the bin box mapped by T."""
    return box_corners(*bounds) @ T[:3, :3].T + T[:3, 3]


def write_binary_stl(path: Path, lo: np.ndarray, hi: np.ndarray) -> None:
    """A closed box as a binary STL (12 triangles), in mm."""
    c = box_corners(lo, hi)
    faces = [
        (0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
        (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3),
    ]  # fmt: skip
    rec = np.zeros(len(faces), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = c[np.array(faces)]
    with open(path, "wb") as fh:
        fh.write(b"binpose test box".ljust(80, b" "))
        fh.write(np.uint32(len(faces)).tobytes())
        fh.write(rec.tobytes())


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
