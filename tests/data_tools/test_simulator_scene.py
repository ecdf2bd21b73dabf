"""Scenes and scanner poses: bins face the scanner like in the reference data."""

from __future__ import annotations

import numpy as np
import pytest

from binpose.errors import BinposeError
from data_tools.simulator import (
    BIN_CLASSES,
    REFERENCE_CAMERA,
    bin_corners,
    build_scene,
    pallet_mesh,
    sample_bin_spec,
    sample_camera_pose,
)


@pytest.mark.parametrize("name", sorted(BIN_CLASSES))
def test_camera_poses_look_at_the_bin_like_the_data(name):
    rng = np.random.default_rng(sorted(BIN_CLASSES).index(name))
    cam = REFERENCE_CAMERA.scaled(516, 386)
    scene = build_scene(rng, sample_bin_spec(rng, name))
    corners = bin_corners(scene.spec)
    rzz, dist = [], []
    for _ in range(40):
        T_cam_world = sample_camera_pose(rng, scene, cam)
        T = T_cam_world @ scene.T_world_bin
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        rzz.append(R[2, 2])
        dist.append(np.linalg.norm(T[:3, 3]))
        uv = cam.project(corners @ R.T + T[:3, 3])
        assert np.all((uv >= 0) & (uv <= [cam.width - 1, cam.height - 1]))
        # the camera is above the floor (world z = 0 is the floor)
        T_world_cam = np.linalg.inv(T_cam_world)
        assert T_world_cam[2, 3] > 300.0
    rzz, dist = np.array(rzz), np.array(dist)
    assert np.all((rzz >= -1.0) & (rzz <= -np.cos(np.radians(40.0)) + 1e-9))
    assert np.all((dist >= 800.0) & (dist <= 1800.0))
    assert rzz.max() > -0.9 and rzz.min() < -0.97  # the tilts vary
    assert dist.std() > 80.0


def test_scene_parts_and_clutter_switch():
    rng = np.random.default_rng(4)
    labels = set()
    for _ in range(20):
        scene = build_scene(rng, sample_bin_spec(rng, "grey_box"))
        assert [o.label for o in scene.objects[:2]] == ["bin", "floor"]
        labels |= {o.label for o in scene.objects}
        lo = scene.objects[0].mesh.bounds[0]
        assert lo[2] in (0.0, pytest.approx(144.0))  # on the floor or on a pallet
    assert {"pallet", "box", "bin2", "item"} <= labels
    bare = build_scene(rng, sample_bin_spec(rng, "carton"), clutter=False)
    assert [o.label for o in bare.objects] == ["bin", "floor"]


def test_pallet_is_a_eur_pallet():
    lo, hi = pallet_mesh().bounds
    np.testing.assert_allclose(lo, [-600, -400, 0])
    np.testing.assert_allclose(hi, [600, 400, 144])


def test_impossible_pose_constraints_are_reported():
    rng = np.random.default_rng(0)
    scene = build_scene(rng, BIN_CLASSES["large_wooden_box"], clutter=False)
    tiny_fov = REFERENCE_CAMERA.scaled(64, 48)
    with pytest.raises(BinposeError, match="no scanner pose"):
        sample_camera_pose(rng, scene, tiny_fov, distance_mm=(300.0, 400.0), max_tries=20)
    with pytest.raises(ValueError, match="max_tilt_deg"):
        sample_camera_pose(rng, scene, tiny_fov, max_tilt_deg=70.0)
