"""Training labels: canonical within the bin symmetry class, det fix, translation in mm."""

from __future__ import annotations

import numpy as np
import pytest

from binpose.data import canonical_label, make_label
from binpose.errors import ScanFormatError
from binpose.scans.types import Scan

FLIP = np.diag([-1.0, -1.0, 1.0])


def transform(R, t):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def test_canonical_label_stays_in_the_symmetry_class_and_obeys_the_rule(make_rotation):
    rng = np.random.default_rng(0)
    flipped = 0
    for _ in range(200):
        R = make_rotation(rng)
        t = rng.normal(0, 300, 3) + np.array([0.0, 0.0, 1200.0])
        Rc, tc = canonical_label(transform(R, t))
        assert Rc.dtype == np.float64 and Rc.shape == (3, 3) and tc.shape == (3,)
        same, flip = np.allclose(Rc, R), np.allclose(Rc, R @ FLIP)
        assert same or flip
        flipped += flip
        assert Rc[0, 1] >= 0  # the rule: camera-x component of the bin's y axis
        np.testing.assert_allclose(Rc @ Rc.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(Rc) == pytest.approx(1.0)
        np.testing.assert_array_equal(tc, t)  # origin on the symmetry axis: t unchanged
        # Both members of the class map to the same label (idempotent, class-invariant).
        np.testing.assert_allclose(canonical_label(transform(R @ FLIP, t))[0], Rc, atol=1e-15)
    assert 50 < flipped < 150  # both branches are exercised


def test_make_label_from_a_scan_and_det_fix_of_left_handed(make_rotation):
    rng = np.random.default_rng(1)
    R = make_rotation(rng)
    left = R.copy()
    left[:, 1] *= -1  # a left-handed human annotation, det = -1
    scan = Scan(
        path="x/scan_001.txt",
        xyz=np.zeros((2, 2, 3), np.float32),
        valid=np.zeros((2, 2), bool),
        T_cam_bin=transform(left, [1.0, 2.0, 1000.0]),
    )
    Rc, tc = make_label(scan)
    assert np.linalg.det(Rc) == pytest.approx(1.0)
    assert np.allclose(Rc, R) or np.allclose(Rc, R @ FLIP)
    np.testing.assert_array_equal(tc, [1.0, 2.0, 1000.0])


def test_make_label_without_annotation_names_the_scan():
    scan = Scan(path="x/scan_002_positions.exr", xyz=np.zeros((2, 2, 3)), valid=np.zeros((2, 2)))
    with pytest.raises(ScanFormatError, match=r"scan_002_positions\.exr.*no annotation"):
        make_label(scan)
    scan.T_cam_bin = np.full((4, 4), np.nan)
    with pytest.raises(ScanFormatError, match="unusable annotation"):
        make_label(scan)
