"""InputSpec, prepare_input (the one path), normalisation statistics over valid pixels."""

from __future__ import annotations

import json

import numpy as np
import pytest

from binpose.data import (
    InputSpec,
    compute_normalisation,
    points_to_input,
    prepare_input,
    resize_points,
    scan_to_points,
)
from binpose.errors import ScanFormatError
from binpose.scans import scan_from_arrays


def spec_for(channels="xyz", width=16, height=12, **kw):
    n = len(channels)
    mean = [10.0, -5.0, 1300.0, 0.5][:n]
    std = [200.0, 150.0, 120.0, 0.2][:n]
    return InputSpec(width, height, channels, mean, std, **kw)


# -- InputSpec ---------------------------------------------------------------------------


def test_spec_round_trips_through_json():
    spec = spec_for("xyzi", resize="nearest", min_valid_fraction=0.25, max_depth_spread_mm=None)
    text = json.dumps(spec.to_dict())
    back = InputSpec.from_dict(json.loads(text))
    assert back == spec
    assert back.mean == (10.0, -5.0, 1300.0, 0.5) and isinstance(back.mean, tuple)
    assert back.shape == (4, 12, 16) and back.num_channels == 4 and back.uses_intensity
    assert spec_for().channel_names == ("x_mm", "y_mm", "z_mm")


def test_spec_from_dict_fills_defaults_of_older_dicts():
    d = {"width": 8, "height": 6, "channels": "xyz", "mean": [0, 0, 1], "std": [1, 1, 1]}
    spec = InputSpec.from_dict(d)
    assert spec.resize == "area" and spec.max_depth_spread_mm == 10.0


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"width": 0}, "width"),
        ({"height": 3.0}, "height"),
        ({"width": True}, "width"),
        ({"channels": "rgb"}, "channels"),
        ({"mean": [0.0, 0.0]}, "one value per channel"),
        ({"std": [1.0, 0.0, 1.0]}, "std must be > 0"),
        ({"mean": [0.0, float("nan"), 0.0]}, "finite"),
        ({"mean": "abc"}, "mean"),
        ({"resize": "cubic"}, "resize"),
        ({"min_valid_fraction": 1.5}, "min_valid_fraction"),
        ({"max_depth_spread_mm": 0}, "max_depth_spread_mm"),
    ],
)
def test_spec_validation_names_the_problem(change, match):
    d = spec_for().to_dict() | change
    with pytest.raises(ValueError, match=match):
        InputSpec.from_dict(d)


def test_spec_from_dict_rejects_unknown_missing_and_future():
    d = spec_for().to_dict()
    with pytest.raises(ValueError, match="unknown keys"):
        InputSpec.from_dict(d | {"colour": 1})
    with pytest.raises(ValueError, match="missing keys"):
        InputSpec.from_dict({k: v for k, v in d.items() if k != "std"})
    with pytest.raises(ValueError, match="version"):
        InputSpec.from_dict(d | {"version": 99})
    with pytest.raises(ValueError, match="dict"):
        InputSpec.from_dict([1, 2])


# -- prepare_input -----------------------------------------------------------------------


@pytest.mark.parametrize("channels", ["xyz", "xyzi"])
def test_prepare_input_shape_dtype_and_normalisation(make_bin_scan, channels):
    scan = make_bin_scan(np.random.default_rng(0))
    spec = spec_for(channels)
    x = prepare_input(scan, spec)
    assert x.shape == spec.shape == (len(channels), 12, 16) and x.dtype == np.float32
    pts = resize_points(scan.xyz, scan.valid, 16, 12, scan.intensity)
    assert pts.valid.any() and not pts.valid.all()
    raw = np.concatenate([np.moveaxis(pts.xyz, -1, 0), pts.intensity[None]])[: len(channels)]
    mean = np.asarray(spec.mean)[:, None, None]
    std = np.asarray(spec.std)[:, None, None]
    expected = np.where(pts.valid, (raw - mean) / std, 0.0)
    np.testing.assert_allclose(x, expected, rtol=1e-5, atol=1e-5)
    assert (x[:, ~pts.valid] == 0).all()
    assert np.abs(x[:, pts.valid]).max() > 0.1


def test_prepare_input_is_the_two_halves(make_bin_scan):
    scan = make_bin_scan(np.random.default_rng(1))
    spec = spec_for("xyzi", width=24, height=10)
    pts = scan_to_points(scan, spec)
    np.testing.assert_array_equal(
        prepare_input(scan, spec), points_to_input(pts.xyz, pts.valid, pts.intensity, spec)
    )


def test_prepare_input_without_intensity_raises_naming_the_scan(make_bin_scan):
    scan = make_bin_scan(np.random.default_rng(2), with_intensity=False, path="s/scan_007.txt")
    with pytest.raises(ScanFormatError, match=r"scan_007\.txt.*no intensity"):
        prepare_input(scan, spec_for("xyzi"))
    assert prepare_input(scan, spec_for("xyz")).shape == (3, 12, 16)


def test_prepare_input_accepts_uploaded_arrays_and_bad_shapes_raise(make_pinhole):
    xyz = make_pinhole(np.full((30, 40), 1300.0))
    scan = scan_from_arrays(xyz, path="upload.exr")
    x = prepare_input(scan, spec_for())
    np.testing.assert_allclose(x[2], 0.0, atol=1e-4)  # z == mean
    with pytest.raises(ValueError, match=r"xyz must be \(H, W, 3\) = \(12, 16, 3\)"):
        points_to_input(xyz, np.ones((30, 40), bool), None, spec_for())


# -- normalisation statistics ------------------------------------------------------------


def test_normalisation_excludes_invalid_pixels(make_bin_scan):
    rng = np.random.default_rng(3)
    scans = [make_bin_scan(rng, invalid_share=0.3) for _ in range(3)]
    mean, std = compute_normalisation(scans, "xyzi", 16, 12)
    resized = [resize_points(s.xyz, s.valid, 16, 12, s.intensity) for s in scans]
    vals = np.concatenate(
        [np.column_stack([p.xyz[p.valid], p.intensity[p.valid]]) for p in resized]
    ).astype(np.float64)
    np.testing.assert_allclose(mean, vals.mean(axis=0), rtol=1e-9)
    np.testing.assert_allclose(std, vals.std(axis=0), rtol=1e-9)
    assert 1200 < mean[2] < 1500  # a real depth, not pulled towards 0 by holes
    with_zeros = np.concatenate([p.xyz[..., 2].ravel() for p in resized])
    assert with_zeros.mean() < mean[2] - 50  # what the reference statistics did


def test_normalisation_of_arrays_matches_scans_and_pools_exactly(make_bin_scan):
    rng = np.random.default_rng(4)
    scans = [make_bin_scan(rng) for _ in range(4)]
    by_scan = compute_normalisation(scans, "xyz", 20, 15)
    by_arrays = compute_normalisation([(s.xyz, s.valid) for s in scans], "xyz", 20, 15)
    np.testing.assert_allclose(by_scan, by_arrays, rtol=1e-12)
    # Pooling is independent of how the pixels are split into scans: one tall image of
    # the four resized scans (already at 20 x 60, so not resized again) gives the same.
    pts = [resize_points(s.xyz, s.valid, 20, 15) for s in scans]
    stacked = compute_normalisation(
        [(np.concatenate([p.xyz for p in pts]), np.concatenate([p.valid for p in pts]))],
        "xyz",
        20,
        60,
    )
    np.testing.assert_allclose(by_scan, stacked, rtol=1e-9)


def test_normalisation_errors():
    with pytest.raises(ValueError, match="no valid pixels"):
        compute_normalisation([(np.zeros((4, 4, 3)), np.zeros((4, 4), bool))], "xyz", 2, 2)
    with pytest.raises(ValueError, match="intensity"):
        compute_normalisation([(np.ones((4, 4, 3)), np.ones((4, 4), bool))], "xyzi", 2, 2)
    with pytest.raises(ValueError, match="channels"):
        compute_normalisation([], "rgb", 2, 2)
    with pytest.raises(ValueError, match="items must be"):
        compute_normalisation([np.zeros((4, 4, 3))], "xyz", 2, 2)


def test_constant_channel_gets_unit_std(make_pinhole):
    xyz = make_pinhole(np.full((8, 8), 1000.0))
    mean, std = compute_normalisation(
        [(xyz, np.ones((8, 8), bool), np.full((8, 8), 0.5))], "xyzi", 4, 4
    )
    assert mean[2] == pytest.approx(1000.0) and std[2] == 1.0 and std[3] == 1.0
