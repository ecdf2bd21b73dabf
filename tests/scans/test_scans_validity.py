"""Physically impossible pixels are dropped and counted (real EXR files written and read)."""

from __future__ import annotations

import numpy as np
import pytest

from binpose.errors import ScanFormatError
from binpose.predictor import check_enough_points
from binpose.scans import WORKING_RANGE_MM, read_scan, sanitize_positions, scan_from_arrays
from binpose.scans.exr import write_positions_exr
from binpose.scans.validity import check_working_range


def _plane(h: int = 30, w: int = 40, z: float = 1000.0) -> np.ndarray:
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    return np.stack([(u - w / 2) * z / 500, (v - h / 2) * z / 500, np.full_like(u, z)], axis=-1)


def test_each_reason_is_counted_and_the_pixels_zeroed():
    xyz = _plane()
    xyz[0, 0] = np.nan
    xyz[0, 1, 0] = np.inf
    xyz[1, :3, 2] = -5.0  # behind the camera
    xyz[2, :4, 2] = 0.0  # z = 0 with x, y != 0: at the camera, impossible
    xyz[3, :5, 2] = 5000.0  # beyond the working range
    xyz[4, :6, 2] = 100.0  # nearer than it
    xyz[5, :7] = 0.0  # no measurement: not dropped, just invalid
    clean, valid, dropped = sanitize_positions(xyz)
    assert dropped.non_finite == 2
    assert dropped.z_not_positive == 3 + 4
    assert dropped.out_of_range == 5 + 6
    assert dropped.total == 2 + 7 + 11
    assert dropped.working_range_mm == WORKING_RANGE_MM
    assert int((~valid).sum()) == dropped.total + 7
    assert np.all(clean[~valid] == 0) and np.all(np.isfinite(clean))
    assert np.isnan(xyz[0, 0, 0])  # the caller's array is untouched
    text = dropped.describe()
    assert "2 non-finite" in text and "z <= 0" in text and "458..2118 mm" in text


def test_a_custom_working_range():
    xyz = _plane(z=3000.0)
    _, valid, dropped = sanitize_positions(xyz)
    assert not valid.any() and dropped.out_of_range == valid.size
    _, valid, dropped = sanitize_positions(xyz, (500.0, 4000.0))
    assert valid.all() and dropped.total == 0
    for bad in ((10.0, 5.0), (float("nan"), 1.0), (-1.0, 10.0), "ab"):
        with pytest.raises(ValueError, match="working range"):
            check_working_range(bad)


@pytest.mark.parametrize(
    "transform, reason",
    [
        (lambda xyz: xyz * np.float32(1e30), "outside the working range"),
        (lambda xyz: xyz * np.array([1, 1, -1], dtype=np.float32), "z <= 0"),
    ],
    ids=["scaled-1e30", "z-negated"],
)
def test_hostile_exr_files_are_refused_in_one_line(tmp_path, transform, reason):
    path = write_positions_exr(tmp_path / "scan_000_positions.exr", transform(_plane()))
    scan = read_scan(path)
    assert not scan.valid.any() and scan.dropped.total == scan.valid.size
    with pytest.raises(ScanFormatError) as info:
        check_enough_points(scan)
    message = str(info.value)
    assert reason in message and "only 0 valid points" in message and "\n" not in message
    assert str(path) in message


def test_a_few_bad_pixels_are_dropped_and_reported_not_fatal(tmp_path):
    xyz = _plane()
    xyz[:2] = np.nan
    scan = scan_from_arrays(xyz)
    check_enough_points(scan)  # plenty left
    assert scan.dropped.non_finite == 2 * 40
    assert scan.dropped.to_dict()["total"] == 80
