"""The numpy checks behind the review: corner disagreement, boxes, point budgets."""

from __future__ import annotations

import numpy as np
import pytest
from testkit import GREY_BOX, corners_for
from vizdata import pose

from binpose.viz.geometry import (
    bounds_from_corners,
    corner_disagreement_mm,
    downsample_valid,
    intensity_to_uint8,
    transform_points,
)
from binpose.viz.review import PoseErrors, PoseEstimate, ReviewThresholds, ScanReview

BOUNDS = np.stack(GREY_BOX)


def test_consistent_corners_agree_in_any_order():
    T = pose(33.0)
    c = corners_for(T)[np.random.default_rng(0).permutation(8)]
    assert corner_disagreement_mm(c, [T], BOUNDS) < 1e-9
    assert corner_disagreement_mm(c, [T]) < 1e-9


def test_a_moved_corner_is_measured_in_mm():
    T = pose(0.0, tilt_deg=0.0)  # bin axes along the camera's (up to signs)
    c = corners_for(T)
    c[3] += (0.0, 0.0, 25.0)
    assert corner_disagreement_mm(c, [T], BOUNDS) == pytest.approx(25.0)
    assert corner_disagreement_mm(c, [T]) == pytest.approx(25.0)  # along one bin axis


def test_a_translation_error_needs_the_stl_bounds():
    T = pose(20.0)
    c = corners_for(T) + np.array([30.0, 0.0, 0.0])  # the whole box shifted: still a box
    assert corner_disagreement_mm(c, [T], BOUNDS) == pytest.approx(30.0)
    assert corner_disagreement_mm(c, [T]) < 1e-6  # the box's shape alone cannot tell


def test_left_handed_file_tries_both_transforms():
    T = pose(50.0)
    T_file = T.copy()
    T_file[:3, 1] *= -1
    asym = (np.array([-234.0, -150.0, -93.0]), np.array([236.0, 182.0, 77.0]))  # y asymmetric
    c = corners_for(T_file, asym)
    bounds = np.stack(asym)
    assert corner_disagreement_mm(c, [T], bounds) > 10.0  # the fixed one does not match ...
    assert corner_disagreement_mm(c, [T_file, T], bounds) < 1e-9  # ... the file's does


def test_bounds_from_corners_recovers_the_box():
    T = pose(-70.0)
    np.testing.assert_allclose(bounds_from_corners(corners_for(T), T), BOUNDS, atol=1e-9)
    with pytest.raises(ValueError, match=r"\(8, 3\)"):
        bounds_from_corners(np.zeros((7, 3)), T)


def test_transform_points_matches_the_matrix():
    T = pose(12.0)
    p = np.random.default_rng(1).normal(size=(5, 3))
    homog = (T @ np.c_[p, np.ones(5)].T).T[:, :3]
    np.testing.assert_allclose(transform_points(T, p), homog, atol=1e-12)


def test_downsample_keeps_only_valid_points_within_budget():
    rng = np.random.default_rng(2)
    xyz = rng.normal(size=(20, 30, 3)).astype(np.float32) + 1000
    valid = rng.random((20, 30)) > 0.3
    xyz[~valid] = 0
    gray = rng.random((20, 30)).astype(np.float32)
    pts, g = downsample_valid(xyz, valid, 50, gray)
    assert pts.shape == (50, 3) and g.shape == (50,)
    flat = {tuple(p) for p in xyz[valid]}
    assert all(tuple(p) in flat for p in pts)
    pts_all, _ = downsample_valid(xyz, valid, 10_000)
    assert len(pts_all) == valid.sum()
    assert downsample_valid(xyz, np.zeros_like(valid), 5)[0].shape == (0, 3)
    with pytest.raises(ValueError, match="max_points"):
        downsample_valid(xyz, valid, 0)


def test_intensity_to_uint8_clips():
    out = intensity_to_uint8(np.array([[-1.0, 0.0, 0.5, 1.0, 2.0, np.nan]]))
    assert out.tolist() == [[0, 0, 128, 255, 255, 0]]


def test_flags_follow_the_thresholds():
    est = PoseEstimate("net", np.eye(3), np.zeros(3))
    r = ScanReview(path="s/scan_000.txt", valid_fraction=0.5, corner_disagreement_mm=6.0)
    r.estimates.append(est)
    r.errors["net"] = PoseErrors(rotation_deg=31.0, translation_mm=99.0)
    flags = r.apply_thresholds(ReviewThresholds())
    assert [f.split(" (")[0] for f in flags] == ["corners-disagree", "far-rotation net"]
    assert r.apply_thresholds(ReviewThresholds(6.0, 31.0, 99.0)) == []
    with pytest.raises(ValueError, match="rotation_error_deg"):
        ReviewThresholds(rotation_error_deg=-1.0)
