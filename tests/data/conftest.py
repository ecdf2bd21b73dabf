"""Scene builders for the binpose.data tests: tiny pinhole scans with known geometry."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from binpose.scans.types import Scan

FX_FULL = 2362.0  # the reference intrinsics at 2064 x 1544


def pinhole_xyz(depth: np.ndarray) -> np.ndarray:
    """(H, W, 3) camera-frame points (mm) of a pinhole camera seeing ``depth`` (H, W) mm.

    The focal length is the reference one scaled to the image width; 0 depth = invalid.
    """
    H, W = depth.shape
    f = FX_FULL * W / 2064.0
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    x = (u - W / 2) / f * depth
    y = (v - H / 2) / f * depth
    return np.stack([x, y, depth], axis=-1).astype(np.float32)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random proper rotation (QR of a Gaussian matrix, sign-fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def facing_rotation(rng: np.random.Generator, tilt_deg: float = 30.0) -> np.ndarray:
    """A bin rotation like the data's: bin z towards the camera (R_zz near -1), any yaw."""
    from binpose.data.augment import axis_angle_to_rotmat

    yaw = axis_angle_to_rotmat(np.array([0.0, 0.0, 1.0]), rng.uniform(0, 2 * np.pi))
    flip = np.diag([1.0, -1.0, -1.0])  # bin z -> -camera z
    axis = np.array([*rng.normal(size=2), 0.0])
    tilt = axis_angle_to_rotmat(axis, np.radians(rng.uniform(0, tilt_deg)))
    return tilt @ flip @ yaw


def bin_scene(
    rng: np.random.Generator,
    width: int = 64,
    height: int = 48,
    *,
    with_intensity: bool = True,
    invalid_share: float = 0.1,
    path: str = "scene/scan_000.txt",
) -> Scan:
    """A small annotated scan: a floor at 1500 mm, a raised box (the "bin") at 1200 mm,
    a shadow band of invalid pixels beside the box and random dropouts."""
    depth = np.full((height, width), 1500.0) + rng.normal(0, 0.5, (height, width))
    r0, r1 = height // 4, 3 * height // 4
    c0, c1 = width // 4, 5 * width // 8
    depth[r0:r1, c0:c1] = 1200.0 + rng.normal(0, 0.5, (r1 - r0, c1 - c0))
    depth[r0:r1, c1 : c1 + max(1, width // 16)] = 0.0  # projector shadow
    depth[rng.random((height, width)) < invalid_share] = 0.0
    xyz = pinhole_xyz(depth)
    valid = depth > 0
    xyz[~valid] = 0.0
    intensity = None
    if with_intensity:
        intensity = np.clip(rng.uniform(0.2, 0.9, (height, width)), 0, 1).astype(np.float32)
    T = np.eye(4)
    T[:3, :3] = facing_rotation(rng)
    T[:3, 3] = xyz[(r0 + r1) // 2, (c0 + c1) // 2]
    return Scan(
        path=path,
        xyz=xyz,
        valid=valid,
        intensity=intensity,
        T_cam_bin=T,
        T_cam_bin_original=T.copy(),
    )


@pytest.fixture(scope="session")
def make_bin_scan() -> Callable[..., Scan]:
    return bin_scene


@pytest.fixture(scope="session")
def make_pinhole() -> Callable[[np.ndarray], np.ndarray]:
    return pinhole_xyz


@pytest.fixture(scope="session")
def make_rotation() -> Callable[[np.random.Generator], np.ndarray]:
    return random_rotation
