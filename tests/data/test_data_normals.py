"""Surface normals from the organised cloud, and the xyzn / xyzin network inputs."""

from __future__ import annotations

import numpy as np
import pytest

from binpose.data import InputSpec, prepare_input
from binpose.data.normalise import ChannelStats
from binpose.data.normals import organised_normals
from binpose.data.resize import ResizedPoints
from binpose.scans.types import Scan


def _plane_depth(H: int, W: int, slope: float) -> np.ndarray:
    """Depth (mm) of a plane z = 1000 + slope * x seen by the pinhole camera."""
    f = 2362.0 * W / 2064.0
    u = np.arange(W) + 0.5
    ray_x = (u - W / 2) / f  # x / z along each column
    z = 1000.0 / (1.0 - slope * ray_x)
    return np.tile(z, (H, 1))


def test_fronto_parallel_plane_faces_the_camera(make_pinhole):
    xyz = make_pinhole(np.full((12, 16), 1000.0))
    n, ok = organised_normals(xyz, np.ones((12, 16), bool))
    assert ok.all()
    np.testing.assert_allclose(n.reshape(-1, 3), [[0, 0, -1]] * (12 * 16), atol=1e-6)


def test_tilted_plane_normal_is_exact(make_pinhole):
    slope = 0.5  # z = 1000 + 0.5 x: normal along (0.5, 0, -1) towards the camera
    xyz = make_pinhole(_plane_depth(10, 20, slope))
    n, ok = organised_normals(xyz, np.ones((10, 20), bool))
    expected = np.array([slope, 0.0, -1.0]) / np.hypot(slope, 1.0)
    np.testing.assert_allclose(n[ok], np.broadcast_to(expected, n[ok].shape), atol=1e-4)


def test_normals_face_the_camera_whatever_the_pixel_order(make_pinhole):
    xyz = make_pinhole(np.full((8, 8), 1200.0))[:, ::-1].copy()  # mirrored image layout
    n, ok = organised_normals(xyz, np.ones((8, 8), bool))
    assert ok.all() and (np.einsum("hwc,hwc->hw", n, xyz) < 0).all()


def test_isolated_and_invalid_pixels_have_no_normal(make_pinhole):
    valid = np.zeros((6, 6), bool)
    valid[1:4, 1:4] = True
    valid[5, 5] = True  # isolated: no valid neighbour
    n, ok = organised_normals(make_pinhole(np.full((6, 6), 900.0)), valid)
    assert not ok[5, 5] and not ok[~valid].any()
    assert (n[~ok] == 0).all()
    assert ok[1:4, 1:4].all()  # edge pixels fall back to one-sided differences


def test_shape_errors_name_the_shapes():
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        organised_normals(np.zeros((4, 4)), np.ones((4, 4), bool))


@pytest.mark.parametrize("channels", ["xyzn", "xyzin"])
def test_prepare_input_with_normal_channels(channels, make_pinhole):
    depth = np.full((24, 32), 1000.0)
    depth[:, :4] = 0.0  # invalid strip
    xyz = make_pinhole(depth)
    valid = depth > 0
    scan = Scan(path="s.txt", xyz=xyz, valid=valid, intensity=np.full((24, 32), 0.5, np.float32))
    C = len(channels) + 2
    spec = InputSpec(16, 12, channels, mean=(0.0,) * C, std=(1.0,) * C)
    x = prepare_input(scan, spec)
    assert x.shape == (C, 12, 16) and spec.uses_normals
    nz = x[-1]
    assert (nz[:, :2] == 0).all()  # invalid pixels: 0 in every channel
    np.testing.assert_allclose(nz[:, 3:], -1.0, atol=1e-5)  # the plane's normal z


def test_channel_statistics_cover_the_normals(make_pinhole):
    xyz = make_pinhole(np.full((8, 8), 1000.0))
    stats = ChannelStats("xyzn")
    stats.update(ResizedPoints(xyz, np.ones((8, 8), bool), None))
    mean, std = stats.result()
    assert len(mean) == 6
    np.testing.assert_allclose(mean[3:], (0.0, 0.0, -1.0), atol=1e-6)
    assert std[5] == 1.0  # a constant channel gets std 1 (no division by ~0)
