"""A hand-made tiny bin dataset for the training tests (z-buffered point splats).

Each scan shows a rectangular open box (600 x 400 mm outer, 110 mm high, 15 mm walls)
standing on a floor, seen from about 1.2 m by a 64 x 48 pinhole camera; the bin's pose
varies per scan (yaw over the full circle, a tilt up to 25 degrees), so the rotation is
learnable from the geometry. Written with binpose.scans.write_scan in the real format.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from testkit import rot

W, H, F = 64, 48, 60.0


def _bin_points(step: float = 12.0) -> tuple[np.ndarray, np.ndarray]:
    """Surface points of the bin and a floor patch (bin frame, mm) and their gray value."""
    pts, gray = [], []

    def grid(u0, u1, v0, v1, fn, g):
        u, v = np.meshgrid(np.arange(u0, u1 + 1e-6, step), np.arange(v0, v1 + 1e-6, step))
        p = fn(u.ravel(), v.ravel())
        pts.append(p)
        gray.append(np.full(len(p), g))

    z0, z1, x, y, w = -42.0, 68.0, 300.0, 200.0, 15.0
    grid(-x + w, x - w, -y + w, y - w, lambda u, v: np.c_[u, v, np.full_like(u, z0 + w)], 0.3)
    for sx in (-1, 1):  # long walls' outer and inner faces, plus the rim
        for off, g in ((x, 0.6), (x - w, 0.5)):
            grid(-y, y, z0, z1, lambda u, v, o=off, s=sx: np.c_[np.full_like(u, s * o), u, v], g)
    for sy in (-1, 1):
        for off, g in ((y, 0.7), (y - w, 0.55)):
            grid(-x, x, z0, z1, lambda u, v, o=off, s=sy: np.c_[u, np.full_like(u, s * o), v], g)
    grid(-x, x, -y, y, lambda u, v: np.c_[u, v, np.full_like(u, z1)], 0.9)  # rim (coarse top)
    keep = []
    p = np.concatenate(pts)
    g = np.concatenate(gray)
    rim = (p[:, 2] == z1) & (np.abs(p[:, 0]) < x - w) & (np.abs(p[:, 1]) < y - w)
    keep = ~rim
    floor_u, floor_v = np.meshgrid(np.arange(-900, 901, 12.0), np.arange(-700, 701, 12.0))
    fl = np.c_[floor_u.ravel(), floor_v.ravel(), np.full(floor_u.size, z0 - 1)]
    outside = (np.abs(fl[:, 0]) > x) | (np.abs(fl[:, 1]) > y)
    return (
        np.concatenate([p[keep], fl[outside]]),
        np.concatenate([g[keep], np.full(int(outside.sum()), 0.15)]),
    )


def render(T_cam_bin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) float32 camera-frame points (mm; 0 = invalid) and (H, W) gray in [0, 1]."""
    p, g = _bin_points()
    pc = p @ T_cam_bin[:3, :3].T + T_cam_bin[:3, 3]
    front = pc[:, 2] > 100
    pc, g = pc[front], g[front]
    u = np.round(F * pc[:, 0] / pc[:, 2] + W / 2).astype(int)
    v = np.round(F * pc[:, 1] / pc[:, 2] + H / 2).astype(int)
    ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    u, v, pc, g = u[ok], v[ok], pc[ok], g[ok]
    order = np.argsort(-pc[:, 2])  # far first, near last: the nearest wins
    xyz = np.zeros((H, W, 3), np.float32)
    gray = np.zeros((H, W), np.float32)
    xyz[v[order], u[order]] = pc[order]
    gray[v[order], u[order]] = g[order]
    return xyz, gray


def random_pose(rng: np.random.Generator) -> np.ndarray:
    """A bin facing the camera: flipped about x, any yaw, a tilt <= 25 deg, ~1.2 m away."""
    yaw = rng.uniform(-180.0, 180.0)  # degrees
    tilt_axis = rng.uniform(0.0, 360.0)
    tilt = rng.uniform(0.0, 25.0)
    R_tilt = rot("z", tilt_axis) @ rot("x", tilt) @ rot("z", -tilt_axis)
    R = R_tilt @ rot("x", 180.0) @ rot("z", yaw)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [rng.uniform(-80, 80), rng.uniform(-60, 60), rng.uniform(1100, 1400)]
    return T


def make_dataset(
    root: Path, scenes: int = 2, scans: int = 6, seed: int = 0, synthetic_scenes: int = 0
) -> Path:
    """Write ``scenes`` x ``scans`` annotated scans under ``root``; returns ``root``."""
    from binpose.scans import write_scan

    rng = np.random.default_rng(seed)
    for s in range(scenes):
        synthetic = s >= scenes - synthetic_scenes
        scene = root / (f"dataset{s}" if synthetic else f"scene{s}")
        for i in range(scans):
            T = random_pose(rng)
            xyz, gray = render(T)
            write_scan(scene, i, xyz, gray, T_cam_bin=T, synthetic=synthetic)
    return root
