"""Augmentation: points and label move together, invalid stays invalid, labels stay
canonical, and a seed fixes everything."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from binpose.data import AugmentConfig, apply_rigid_motion, augment_sample, make_label
from binpose.data.augment import axis_angle_to_rotmat
from binpose.data.resize import resize_points
from binpose.symmetry import canonicalize_bin_rotation

FLIP = np.diag([-1.0, -1.0, 1.0])
RIGID = AugmentConfig(
    rotation_deg=15.0, translation_mm=30.0, depth_noise_mm=0.0, dropout=0.0, intensity_gain=0.0
)


def sample(make_bin_scan, seed=0):
    scan = make_bin_scan(np.random.default_rng(seed), width=48, height=36)
    pts = resize_points(scan.xyz, scan.valid, 24, 18, scan.intensity)
    R, t = make_label(scan)
    return pts, R, t


def to_bin(xyz, valid, R, t):
    """Valid points in the bin frame: R^T (p - t), (N, 3) mm."""
    return (xyz[valid].astype(np.float64) - t) @ R


def assert_same_in_bin_frame(b_new, b_old, atol):
    """Equal, or equal after the bin's 180-degree symmetry (the label was re-canonicalised)."""
    direct = np.abs(b_new - b_old).max()
    flipped = np.abs(b_new - b_old @ FLIP).max()
    assert min(direct, flipped) < atol, (direct, flipped)
    return flipped < direct


def test_rodrigues_matches_scipy():
    rng = np.random.default_rng(0)
    for _ in range(20):
        axis, angle = rng.normal(size=3), rng.uniform(-np.pi, np.pi)
        ref = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
        np.testing.assert_allclose(axis_angle_to_rotmat(axis, angle), ref, atol=1e-12)
    with pytest.raises(ValueError, match="axis"):
        axis_angle_to_rotmat(np.zeros(3), 1.0)


@pytest.mark.parametrize("centre", ["bin", "points"])
def test_points_and_label_move_together(make_bin_scan, centre):
    pts, R, t = sample(make_bin_scan)
    cfg = AugmentConfig(**(RIGID.to_dict() | {"rotation_centre": centre}))
    before = to_bin(pts.xyz, pts.valid, R, t)
    moved_any = False
    for seed in range(10):
        out = augment_sample(*pts, R, t, np.random.default_rng(seed), cfg)
        np.testing.assert_array_equal(out.valid, pts.valid)
        assert (out.xyz[~out.valid] == 0).all() and (out.intensity[~out.valid] == 0).all()
        assert out.xyz.dtype == np.float32 and out.R.dtype == np.float64
        after = to_bin(out.xyz, out.valid, out.R, out.t)
        assert_same_in_bin_frame(after, before, atol=0.05)  # float32 points, mm
        moved_any |= np.abs(out.xyz - pts.xyz).max() > 5.0
        # The motion is as large as configured, no larger.
        dR = out.R @ R.T
        cand = [dR, out.R @ FLIP @ R.T]
        angle = min(np.degrees(np.arccos(np.clip((np.trace(m) - 1) / 2, -1, 1))) for m in cand)
        assert angle <= 15.0 + 1e-6
        if centre == "bin":
            assert np.abs(out.t - t).max() <= 30.0 + 1e-9
        assert out.R[0, 1] >= 0  # canonical
    assert moved_any


def test_motion_crossing_the_canonical_boundary_is_recanonicalised(make_bin_scan):
    """R[0, 1] just above 0; a 5-degree turn about the camera z pushes it below: the label
    must come back as dR R diag(-1, -1, 1), not dR R."""
    pts, _, t = sample(make_bin_scan)
    R = axis_angle_to_rotmat(np.array([0.0, 0.0, 1.0]), np.radians(2.0)) @ np.diag(
        [1.0, -1.0, -1.0]
    )
    assert 0 < R[0, 1] < 0.1 and np.allclose(canonicalize_bin_rotation(R), R)
    dR = axis_angle_to_rotmat(np.array([0.0, 0.0, 1.0]), np.radians(-5.0))
    assert (dR @ R)[0, 1] < 0  # the raw moved label is not canonical
    xyz, R_new, t_new = apply_rigid_motion(pts.xyz, pts.valid, R, t, dR, np.zeros(3), t)
    np.testing.assert_allclose(R_new, dR @ R @ FLIP, atol=1e-12)
    assert R_new[0, 1] > 0
    np.testing.assert_allclose(t_new, t, atol=1e-9)
    assert_same_in_bin_frame(
        to_bin(xyz, pts.valid, R_new, t_new), to_bin(pts.xyz, pts.valid, R, t), atol=0.05
    )


def test_random_motions_that_cross_the_boundary_are_recanonicalised(make_bin_scan):
    pts, _, t = sample(make_bin_scan)
    R = axis_angle_to_rotmat(np.array([0.0, 0.0, 1.0]), np.radians(1.0)) @ np.diag(
        [1.0, -1.0, -1.0]
    )
    crossed = 0
    for seed in range(40):
        out = augment_sample(*pts, R, t, np.random.default_rng(seed), RIGID)
        assert out.R[0, 1] >= 0
        flipped = assert_same_in_bin_frame(
            to_bin(out.xyz, out.valid, out.R, out.t), to_bin(pts.xyz, pts.valid, R, t), 0.05
        )
        crossed += flipped
    assert 0 < crossed < 40  # both sides of the boundary were reached


def test_apply_rigid_motion_formula():
    rng = np.random.default_rng(5)
    xyz = rng.normal(0, 100, (3, 4, 3)).astype(np.float32) + np.float32([0, 0, 1000])
    valid = rng.random((3, 4)) > 0.3
    xyz[~valid] = 0
    R = canonicalize_bin_rotation(Rotation.random(random_state=1).as_matrix())
    t, c, dt = np.array([5.0, -3.0, 1100.0]), np.array([10.0, 20.0, 900.0]), rng.normal(0, 9, 3)
    dR = Rotation.from_rotvec([0.1, -0.05, 0.2]).as_matrix()
    out, R2, t2 = apply_rigid_motion(xyz, valid, R, t, dR, dt, c)
    np.testing.assert_allclose(out[valid], (xyz[valid] - c) @ dR.T + c + dt, atol=1e-3)
    assert (out[~valid] == 0).all()
    np.testing.assert_allclose(t2, dR @ (t - c) + c + dt, atol=1e-9)
    np.testing.assert_allclose(R2, canonicalize_bin_rotation(dR @ R), atol=1e-12)


def test_depth_noise_is_along_the_ray(make_bin_scan):
    pts, R, t = sample(make_bin_scan)
    cfg = AugmentConfig(**(AugmentConfig.off().to_dict() | {"depth_noise_mm": 2.0}))
    out = augment_sample(*pts, R, t, np.random.default_rng(0), cfg)
    p, q = pts.xyz[pts.valid].astype(np.float64), out.xyz[out.valid].astype(np.float64)
    d = q - p
    along = np.einsum("nc,nc->n", d, p / np.linalg.norm(p, axis=1, keepdims=True))
    across = np.linalg.norm(d - along[:, None] * p / np.linalg.norm(p, axis=1, keepdims=True), 1)
    assert across.max() < 1e-3 * 5
    assert 1.7 < along.std() < 2.3
    np.testing.assert_array_equal(out.R, R)
    np.testing.assert_array_equal(out.t, t)


def test_dropout_sets_pixels_invalid_and_zero(make_bin_scan):
    pts, R, t = sample(make_bin_scan)
    cfg = AugmentConfig(**(AugmentConfig.off().to_dict() | {"dropout": 0.3}))
    out = augment_sample(*pts, R, t, np.random.default_rng(0), cfg)
    assert not (out.valid & ~pts.valid).any()  # never revives an invalid pixel
    dropped = pts.valid & ~out.valid
    assert 0.2 < dropped.sum() / pts.valid.sum() < 0.4
    assert (out.xyz[~out.valid] == 0).all() and (out.intensity[~out.valid] == 0).all()
    np.testing.assert_array_equal(out.xyz[out.valid], pts.xyz[out.valid])


def test_intensity_gain_and_off_is_identity(make_bin_scan):
    pts, R, t = sample(make_bin_scan)
    off = augment_sample(*pts, R, t, np.random.default_rng(0), AugmentConfig.off())
    for a, b in zip(off, (*pts, R, t), strict=True):
        np.testing.assert_array_equal(a, b)
    assert not AugmentConfig.off().enabled and AugmentConfig().enabled
    cfg = AugmentConfig(**(AugmentConfig.off().to_dict() | {"intensity_gain": 0.5}))
    out = augment_sample(*pts, R, t, np.random.default_rng(0), cfg)
    ratio = out.intensity[pts.valid] / pts.intensity[pts.valid]
    assert np.ptp(ratio[out.intensity[pts.valid] < 1]) < 1e-5  # one gain for the image
    assert 0.5 <= ratio.min() and ratio.max() <= 1.5 and not np.allclose(ratio, 1)
    assert out.intensity.max() <= 1.0


def test_a_seed_fixes_the_sample(make_bin_scan):
    pts, R, t = sample(make_bin_scan)
    a = augment_sample(*pts, R, t, np.random.default_rng(7), AugmentConfig())
    b = augment_sample(*pts, R, t, np.random.default_rng(7), AugmentConfig())
    c = augment_sample(*pts, R, t, np.random.default_rng(8), AugmentConfig())
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.xyz, c.xyz) and not np.allclose(a.R, c.R)
    # The inputs are not modified.
    pts2, _, _ = sample(make_bin_scan)
    np.testing.assert_array_equal(pts.xyz, pts2.xyz)


def test_config_validation_and_round_trip():
    cfg = AugmentConfig(rotation_deg=5, dropout=0.1)
    assert AugmentConfig.from_dict(cfg.to_dict()) == cfg
    for bad, match in [
        ({"rotation_deg": -1}, "rotation_deg"),
        ({"rotation_deg": 200}, "rotation_deg"),
        ({"translation_mm": float("inf")}, "translation_mm"),
        ({"dropout": 1.0}, "dropout"),
        ({"intensity_gain": -0.1}, "intensity_gain"),
        ({"rotation_centre": "origin"}, "rotation_centre"),
    ]:
        with pytest.raises(ValueError, match=match):
            AugmentConfig(**bad)
    with pytest.raises(ValueError, match="unknown keys"):
        AugmentConfig.from_dict({"blur": 1})
