"""The scanner model on scenes whose answer can be computed by hand.

World = camera frame in most tests (``T_cam_world = I``): the camera at the origin looks
along +z, the projector sits at (350, 0, 0) mm.
"""

from __future__ import annotations

import numpy as np
import pytest

from data_tools.simulator import (
    REFERENCE_CAMERA,
    PinholeCamera,
    RayScene,
    ScannerModel,
    SceneObject,
    TriMesh,
    box_mesh,
    cast_camera_rays,
    simulate_scan,
)
from data_tools.simulator.meshes import make_transform, rot_y

CAM = REFERENCE_CAMERA.scaled(160, 120)


def plane_at(z_mm: float, half: float = 3000.0, tilt_deg: float = 0.0) -> TriMesh:
    """A square facing the camera (normal -z) at depth ``z_mm``, tilted about camera y."""
    v = np.array([[-half, -half, 0], [-half, half, 0], [half, half, 0], [half, -half, 0]], float)
    mesh = TriMesh(v, np.array([[0, 1, 2], [0, 2, 3]]))
    return mesh.transformed(make_transform(rot_y(np.radians(tilt_deg)), (0, 0, z_mm)))


def test_intrinsics_scale_like_an_area_resize():
    cam = REFERENCE_CAMERA.scaled(516, 386)
    assert cam.fx == pytest.approx(2362 / 4) and cam.fy == pytest.approx(2362 / 4)
    assert cam.cx == pytest.approx((1032 + 0.5) / 4 - 0.5)
    assert cam.cy == pytest.approx((772 + 0.5) / 4 - 0.5)
    # the full image's pixel centre maps to the reduced image's pixel centre
    d = cam.ray_directions()
    uv = cam.project(d.reshape(-1, 3)).reshape(386, 516, 2)
    np.testing.assert_allclose(uv[..., 0], np.arange(516)[None, :].repeat(386, 0), atol=1e-3)
    np.testing.assert_allclose(uv[..., 1], np.arange(386)[:, None].repeat(516, 1), atol=1e-3)
    with pytest.raises(ValueError, match="positive"):
        PinholeCamera(0, 10, 1, 1, 0, 0)


def test_ideal_scan_of_a_plane_is_exact():
    scene = RayScene([SceneObject(plane_at(1000.0), 0.6, "wall")])
    scan = simulate_scan(scene, np.eye(4), CAM, ScannerModel.ideal())
    assert scan.valid.all()
    np.testing.assert_allclose(scan.xyz[..., 2], 1000.0, atol=1e-3)
    expected = CAM.ray_directions() * 1000.0
    np.testing.assert_allclose(scan.xyz, expected, atol=1e-2)
    # intensity: albedo x (ambient + Lambert x fall-off): brighter on the projector's side
    assert 0.0 < scan.intensity.min() and scan.intensity.max() <= 1.0
    assert scan.intensity[:, 100:].mean() > scan.intensity[:, :60].mean()
    darker = simulate_scan(
        RayScene([SceneObject(plane_at(1000.0), 0.3, "wall")]), np.eye(4), CAM, ScannerModel.ideal()
    )
    np.testing.assert_allclose(darker.intensity, scan.intensity / 2, rtol=1e-5)


@pytest.mark.parametrize("z", [400.0, 2200.0])
def test_outside_the_working_range_is_invalid(z):
    scene = RayScene([SceneObject(plane_at(z), 0.6, "wall")])
    scan = simulate_scan(scene, np.eye(4), CAM, ScannerModel.ideal())
    assert not scan.valid.any()
    assert np.all(scan.xyz == 0.0)  # invalid = (0, 0, 0), never NaN
    assert not np.signbit(scan.xyz).any()  # +0.0, not -0.0


def test_projector_shadow_beside_a_box_matches_geometry():
    """A 200 mm tall box on a floor 1000 mm below the camera (looking straight down).

    The projector at x = +350 mm throws the box top's shadow onto the floor over
    x in [350 - 450 / 0.8, 350 - 250 / 0.8] = [-212.5, 37.5], |y| <= 125; the camera sees
    the floor only outside the box top's silhouette |x|, |y| > 125. So the floor strip
    -212.5 < x < -125, |y| < 125 is seen by the camera, unlit, and must be invalid; the
    floor elsewhere (x > 125 in particular, the side away from the shadow) is valid.
    """
    floor = SceneObject(plane_at(1000.0), 0.5, "floor")
    box = SceneObject(box_mesh((-100, -100, 800), (100, 100, 1000)), 0.5, "box")
    scene = RayScene([floor, box])
    cam = REFERENCE_CAMERA.scaled(240, 180)
    scan = simulate_scan(scene, np.eye(4), cam, ScannerModel.ideal())
    d = cam.ray_directions()
    x_floor, y_floor = d[..., 0] * 1000.0, d[..., 1] * 1000.0
    on_floor = scan.labels == 0
    m = 4.0  # mm margin against pixel-edge effects
    in_shadow = (x_floor > -212.5 + m) & (x_floor < -125 - m) & (np.abs(y_floor) < 125 - m)
    assert in_shadow.sum() > 50
    assert np.all(on_floor[in_shadow] & scan.camera_hit[in_shadow])  # camera sees them ...
    assert not scan.valid[in_shadow].any()  # ... but they are invalid
    assert not scan.projector_lit[in_shadow].any()
    lit_floor = on_floor & ~(
        (x_floor > -212.5 - m) & (x_floor < 37.5 + m) & (np.abs(y_floor) < 125 + m)
    )
    assert scan.valid[lit_floor].all()
    assert scan.valid[scan.labels == 1].mean() > 0.99  # the box top is lit
    # without a baseline there is no shadow at all
    flat = simulate_scan(scene, np.eye(4), cam, ScannerModel.ideal(baseline_mm=0.0))
    assert flat.valid[in_shadow].all()


def test_noise_grows_with_distance_and_incidence():
    rng = np.random.default_rng(0)
    scanner = ScannerModel(speckle_dropout=0.0, min_signal=0.0)
    stds = {}
    for z, tilt in ((800.0, 0.0), (1800.0, 0.0), (1000.0, 0.0), (1000.0, 55.0)):
        scene = RayScene([SceneObject(plane_at(z, tilt_deg=tilt), 0.6, "wall")])
        scan = simulate_scan(scene, np.eye(4), CAM, scanner, rng)
        ideal = simulate_scan(scene, np.eye(4), CAM, ScannerModel.ideal())
        both = scan.valid & ideal.valid
        assert both.mean() > 0.5
        stds[(z, tilt)] = float(np.std(scan.xyz[..., 2][both] - ideal.xyz[..., 2][both]))
    assert 0.1 < stds[(800.0, 0.0)] < stds[(1800.0, 0.0)] < 1.5  # the PhoXi's 0.1..1 mm
    assert stds[(1000.0, 55.0)] > 1.4 * stds[(1000.0, 0.0)]


def test_steep_surfaces_drop_out():
    rng = np.random.default_rng(1)
    shares = []
    for tilt in (0.0, 60.0, 84.0):
        scene = RayScene([SceneObject(plane_at(1200.0, tilt_deg=tilt), 0.6, "wall")])
        scan = simulate_scan(scene, np.eye(4), CAM, ScannerModel(), rng)
        shares.append(scan.valid[scan.camera_hit].mean())
    assert shares[0] > 0.97 and shares[1] > 0.5 and shares[2] < 0.3
    # dark surfaces return too little light
    dark = RayScene([SceneObject(plane_at(1200.0), 0.01, "wall")])
    assert simulate_scan(dark, np.eye(4), CAM, ScannerModel(), rng).valid.mean() < 0.05


def test_same_generator_state_gives_identical_scans():
    scene = RayScene(
        [
            SceneObject(plane_at(1500.0), 0.3, "floor"),
            SceneObject(box_mesh((-200, -150, 1300), (150, 100, 1500)), 0.7, "box"),
        ]
    )
    T = make_transform(rot_y(0.2), (30, -20, 0))
    a = simulate_scan(scene, T, CAM, ScannerModel(), np.random.default_rng(5))
    b = simulate_scan(scene, T, CAM, ScannerModel(), np.random.default_rng(5))
    c = simulate_scan(scene, T, CAM, ScannerModel(), np.random.default_rng(6))
    assert np.array_equal(a.xyz, b.xyz) and np.array_equal(a.intensity, b.intensity)
    assert not np.array_equal(a.xyz, c.xyz)


def test_camera_pose_moves_the_points():
    """Points are in the camera frame: moving the camera by T moves them by T^-1."""
    box = SceneObject(box_mesh((-100, -100, 900), (100, 100, 1100)), 0.6, "box")
    scene = RayScene([box])
    T_cam_world = make_transform(rot_y(np.radians(10)), (50.0, 0.0, 100.0))
    scan = simulate_scan(scene, T_cam_world, CAM, ScannerModel.ideal(baseline_mm=0.0))
    pts = scan.xyz[scan.valid]
    assert len(pts) > 100
    world = (pts - T_cam_world[:3, 3]) @ T_cam_world[:3, :3]  # R^T (p - t)
    # every measured point lies on the box's faces
    lo, hi = np.array([-100, -100, 900]), np.array([100, 100, 1100])
    assert np.all((world >= lo - 1e-2) & (world <= hi + 1e-2))
    on_face = np.min(np.abs(np.concatenate([world - lo, hi - world], axis=1)), axis=1)
    assert on_face.max() < 1e-2
    # the bare ray cast (the benchmark's baseline) agrees on the depths
    ray = cast_camera_rays(scene, T_cam_world, CAM)
    np.testing.assert_allclose(
        ray["t_hit"].reshape(CAM.height, CAM.width)[scan.valid], pts[:, 2], atol=1e-3
    )


def test_simulate_scan_validates_its_inputs():
    scene = RayScene([SceneObject(plane_at(1000.0), 0.6, "wall")])
    with pytest.raises(ValueError, match="rng"):
        simulate_scan(scene, np.eye(4), CAM, ScannerModel())
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        simulate_scan(scene, np.eye(3), CAM, ScannerModel.ideal())
    with pytest.raises(ValueError, match="at least one"):
        RayScene([])


def test_bin_walls_cast_projector_shadows():
    """In a real bin scene, the camera sees floor or bin floor beside the walls that the
    projector cannot light: those pixels exist and are invalid."""
    from data_tools.simulator import BIN_CLASSES, build_scene, sample_camera_pose

    rng = np.random.default_rng(2)
    scene = build_scene(rng, BIN_CLASSES["large_wooden_box"], clutter=False)
    ray_scene = RayScene(scene.objects)
    cam = REFERENCE_CAMERA.scaled(258, 193)
    on_bin = []
    for _ in range(3):
        T = sample_camera_pose(rng, scene, cam)
        scan = simulate_scan(ray_scene, T, cam, ScannerModel(), rng)
        shadow = scan.camera_hit & ~scan.projector_lit
        assert shadow.mean() > 0.01
        assert not scan.valid[shadow].any()
        on_bin.append(int((scan.labels[shadow] == 0).sum()))
    # besides the floor around it, the walls shadow the bin's own inside
    assert min(on_bin) > 20
