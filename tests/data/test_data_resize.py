"""Validity-aware resize: no invalid zeros in valid cells, no flying points, any factor."""

from __future__ import annotations

import numpy as np
import pytest

from binpose._deps import import_cv2
from binpose.data.resize import nearest_indices, resize_points

# (source W, H) -> (target W, H): integer, non-integer, mixed and upscaling factors.
SIZES = [
    ((64, 48), (16, 12)),  # 4x
    ((103, 77), (40, 30)),  # non-integer, different per axis
    ((64, 48), (48, 20)),  # mild and strong
    ((30, 20), (45, 50)),  # upscaling, non-integer
    ((40, 30), (25, 60)),  # down in x, up in y
]


def smooth_surface(make_pinhole, w, h, seed=0):
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(0, 1, w), np.linspace(0, 1, h))
    depth = 1200 + 100 * u + 60 * v**2 + rng.normal(0, 0.2, (h, w))
    return make_pinhole(depth)


@pytest.mark.parametrize(("src", "dst"), SIZES)
def test_all_valid_equals_plain_area_resize(make_pinhole, src, dst):
    cv2 = import_cv2()
    xyz = smooth_surface(make_pinhole, *src)
    valid = np.ones(xyz.shape[:2], bool)
    intensity = np.random.default_rng(1).uniform(0, 1, xyz.shape[:2]).astype(np.float32)
    plain = cv2.resize(xyz, dst, interpolation=cv2.INTER_AREA)
    plain_i = cv2.resize(intensity, dst, interpolation=cv2.INTER_AREA)
    for guard in (None, 10.0):  # a smooth surface never trips the spread guard
        out = resize_points(xyz, valid, *dst, intensity, max_depth_spread_mm=guard)
        assert out.xyz.shape == (dst[1], dst[0], 3) and out.xyz.dtype == np.float32
        assert out.valid.all()
        np.testing.assert_allclose(out.xyz, plain, atol=2e-3, rtol=0)
        np.testing.assert_allclose(out.intensity, plain_i, atol=1e-5)


@pytest.mark.parametrize(("src", "dst"), SIZES)
def test_invalid_zeros_never_leak_into_valid_cells(make_pinhole, src, dst):
    """A surface next to a hole keeps its true depth; a plain resize would pull it to 0."""
    cv2 = import_cv2()
    w, h = src
    depth = np.full((h, w), 1500.0)
    rng = np.random.default_rng(2)
    depth[:, : int(w * 0.37)] = 0.0  # a hole whose edge falls inside target cells
    depth[rng.random((h, w)) < 0.2] = 0.0  # and scattered dropouts
    xyz = make_pinhole(depth)
    valid = depth > 0
    intensity = np.where(valid, 0.5, 1.0).astype(np.float32)  # invalid pixels are bright
    out = resize_points(xyz, valid, *dst, intensity)
    assert out.valid.any() and not out.valid.all()
    np.testing.assert_allclose(out.xyz[out.valid][:, 2], 1500.0, atol=1e-3)
    np.testing.assert_allclose(out.intensity[out.valid], 0.5, atol=1e-6)
    assert (out.xyz[~out.valid] == 0).all() and (out.intensity[~out.valid] == 0).all()
    # The bug this guards against: the reference's plain averaging.
    naive = cv2.resize(xyz, dst, interpolation=cv2.INTER_AREA)[..., 2]
    assert ((naive > 1) & (naive < 1400)).any()


@pytest.mark.parametrize(("src", "dst"), SIZES)
@pytest.mark.parametrize("edge", [0.31, 0.5, 0.77])
def test_depth_edge_makes_no_flying_points(make_pinhole, src, dst, edge):
    """Between a near (1000 mm) and a far (1500 mm) surface no point appears in between."""
    w, h = src
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    near = u + 0.6 * v < edge * (w + 0.6 * h)  # a slanted edge, not aligned to the grid
    depth = np.where(near, 1000.0, 1500.0)
    xyz = make_pinhole(depth)
    valid = np.ones((h, w), bool)
    out = resize_points(xyz, valid, *dst)
    z = out.xyz[out.valid][:, 2]
    assert out.valid.all()
    off = np.minimum(np.abs(z - 1000.0), np.abs(z - 1500.0))
    assert off.max() < 1.0, f"flying points: {np.sort(off)[-5:]} mm from both surfaces"
    assert (np.abs(z - 1000) < 1).any() and (np.abs(z - 1500) < 1).any()
    # Without the guard the same edge does produce flying points (the test can fail).
    unguarded = resize_points(xyz, valid, *dst, max_depth_spread_mm=None)
    zu = unguarded.xyz[unguarded.valid][:, 2]
    assert (np.minimum(np.abs(zu - 1000), np.abs(zu - 1500)) > 5).any()


def test_spread_guard_bounds_the_distance_to_a_surface(make_pinhole):
    """Two surfaces closer than the guard's reach: every output point is within
    max_depth_spread_mm of one of them (the bound of the module docstring)."""
    rng = np.random.default_rng(3)
    for gap in (8.0, 15.0, 25.0, 60.0):
        w, h = 97, 71
        near = rng.random((h, w)) < rng.uniform(0.1, 0.9)
        depth = np.where(near, 1200.0, 1200.0 + gap)
        xyz = make_pinhole(depth)
        for spread in (3.0, 10.0):
            out = resize_points(xyz, np.ones((h, w), bool), 23, 17, max_depth_spread_mm=spread)
            z = out.xyz[out.valid][:, 2]
            off = np.minimum(np.abs(z - 1200.0), np.abs(z - 1200.0 - gap))
            assert off.max() <= spread + 1e-3


def test_averaging_reduces_noise_on_a_far_surface(make_pinhole):
    """Float32 second moments stay precise far away: the guard does not fire on a noisy
    plane at 2 m, so the noise is averaged down (16 pixels per cell: 4x less)."""
    rng = np.random.default_rng(4)
    depth = 2000.0 + rng.normal(0, 1.0, (192, 256))
    xyz = make_pinhole(depth)
    out = resize_points(xyz, np.ones(depth.shape, bool), 64, 48)
    resid = out.xyz[..., 2] - 2000.0
    assert resid.std() < 0.4
    assert np.abs(resid).max() < 2.0


def test_min_valid_fraction_is_a_majority_rule(make_pinhole):
    depth = np.full((8, 8), 1000.0)
    depth[:, :2] = 0.0  # cells of 4x4: left cells are 50 % valid
    depth[:4, 4:7] = 0.0  # top-right cell is 25 % valid
    xyz = make_pinhole(depth)
    valid = depth > 0
    out = resize_points(xyz, valid, 2, 2)
    assert out.valid.tolist() == [[True, False], [True, True]]
    loose = resize_points(xyz, valid, 2, 2, min_valid_fraction=0.25)
    assert loose.valid.all()
    strict = resize_points(xyz, valid, 2, 2, min_valid_fraction=1.0)
    assert strict.valid.tolist() == [[False, False], [False, True]]
    np.testing.assert_allclose(loose.xyz[..., 2], 1000.0, atol=1e-3)


def test_guarded_cell_takes_its_nearest_pixel_or_becomes_invalid(make_pinhole):
    depth = np.full((4, 4), 1000.0)
    depth[:, 2:] = 2000.0  # a 1 m step inside the single cell
    xyz = make_pinhole(depth)
    valid = np.ones((4, 4), bool)
    out = resize_points(xyz, valid, 1, 1)
    np.testing.assert_array_equal(out.xyz[0, 0], xyz[2, 2])  # the centre pixel
    valid[2, 2] = False
    out = resize_points(xyz, valid, 1, 1)
    assert not out.valid[0, 0] and (out.xyz == 0).all()


@pytest.mark.parametrize(("src", "dst"), SIZES)
def test_nearest_returns_measured_pixels(make_pinhole, src, dst):
    rng = np.random.default_rng(5)
    xyz = smooth_surface(make_pinhole, *src)
    valid = rng.random(xyz.shape[:2]) > 0.3
    xyz[~valid] = 0
    intensity = rng.uniform(0, 1, xyz.shape[:2]).astype(np.float32)
    out = resize_points(xyz, valid, *dst, intensity, method="nearest")
    iy = nearest_indices(src[1], dst[1])
    ix = nearest_indices(src[0], dst[0])
    np.testing.assert_array_equal(out.valid, valid[np.ix_(iy, ix)])
    np.testing.assert_array_equal(out.xyz, xyz[np.ix_(iy, ix)])
    np.testing.assert_array_equal(out.intensity, np.where(out.valid, intensity[np.ix_(iy, ix)], 0))


def test_nearest_indices_match_opencv():
    cv2 = import_cv2()
    for src, dst in [(9, 4), (10, 3), (7, 7), (5, 12), (1544, 386), (2064, 258)]:
        ramp = np.arange(src, dtype=np.float32)[None, :]
        ref = cv2.resize(ramp, (dst, 1), interpolation=cv2.INTER_NEAREST_EXACT)[0]
        ours = nearest_indices(src, dst)
        centre = (np.arange(dst) + 0.5) * src / dst  # the cell centres in source pixels
        tie = np.isclose(centre, np.round(centre))  # on a pixel border: either is right
        np.testing.assert_array_equal(ours[~tie], ref[~tie].astype(np.int64))
        assert (np.abs(ours - ref) <= 1).all()
        assert ((ours <= centre) & (centre <= ours + 1)).all()


def test_integer_upscale_replicates_pixels(make_pinhole):
    rng = np.random.default_rng(6)
    xyz = smooth_surface(make_pinhole, 10, 8)
    valid = rng.random((8, 10)) > 0.3
    xyz[~valid] = 0
    out = resize_points(xyz, valid, 30, 16)
    np.testing.assert_array_equal(out.valid, np.repeat(np.repeat(valid, 2, 0), 3, 1))
    np.testing.assert_allclose(out.xyz, np.repeat(np.repeat(xyz, 2, 0), 3, 1), atol=1e-3, rtol=0)


def test_non_finite_points_are_invalid_and_all_invalid_is_all_zero(make_pinhole):
    xyz = make_pinhole(np.full((12, 16), 1000.0))
    valid = np.ones((12, 16), bool)
    xyz[:, :8] = np.nan  # marked valid, but NaN
    out = resize_points(xyz, valid, 4, 3)
    assert out.valid[:, 2:].all() and not out.valid[:, :2].any()
    assert np.isfinite(out.xyz).all()
    empty = resize_points(xyz, np.zeros((12, 16), bool), 4, 3, np.ones((12, 16)))
    assert not empty.valid.any() and (empty.xyz == 0).all() and (empty.intensity == 0).all()


def test_same_size_is_a_masked_copy(make_pinhole):
    xyz = make_pinhole(np.full((6, 5), 900.0))
    valid = np.ones((6, 5), bool)
    valid[0, 0] = False
    out = resize_points(xyz, valid, 5, 6)
    assert out.xyz is not xyz
    assert (out.xyz[0, 0] == 0).all()
    np.testing.assert_array_equal(out.xyz[valid], xyz[valid])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"width": 0}, "width"),
        ({"height": 2.5}, "height"),
        ({"method": "bilinear"}, "method"),
        ({"min_valid_fraction": 0.0}, "min_valid_fraction"),
        ({"max_depth_spread_mm": -1.0}, "max_depth_spread_mm"),
    ],
)
def test_bad_parameters_raise(make_pinhole, kwargs, match):
    xyz = make_pinhole(np.full((6, 5), 900.0))
    args = {"width": 3, "height": 3} | kwargs
    with pytest.raises(ValueError, match=match):
        resize_points(xyz, np.ones((6, 5), bool), **args)


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match=r"xyz must be \(H, W, 3\)"):
        resize_points(np.zeros((4, 4)), np.ones((4, 4), bool), 2, 2)
    with pytest.raises(ValueError, match="valid must be"):
        resize_points(np.zeros((4, 4, 3)), np.ones((4, 5), bool), 2, 2)
    with pytest.raises(ValueError, match="intensity must be"):
        resize_points(np.zeros((4, 4, 3)), np.ones((4, 4), bool), 2, 2, np.zeros((3, 4)))


@pytest.mark.parametrize("junk", [np.nan, np.inf, -7.0, 1e6])
def test_values_at_invalid_pixels_are_ignored(make_pinhole, junk):
    depth = np.full((24, 32), 1000.0)
    valid = np.random.default_rng(7).random((24, 32)) > 0.4
    clean = make_pinhole(depth)
    clean[~valid] = 0
    dirty = clean.copy()
    dirty[~valid] = junk
    for method in ("area", "nearest"):
        a = resize_points(clean, valid, 10, 7, method=method)
        b = resize_points(dirty, valid, 10, 7, method=method)
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_allclose(a.xyz, b.xyz, atol=1e-3)
        assert np.isfinite(b.xyz).all()


def test_views_and_other_dtypes_are_accepted(make_pinhole):
    xyz = smooth_surface(make_pinhole, 64, 48).astype(np.float64)
    valid = np.ones((48, 64), bool)
    ref = resize_points(xyz[::2, ::2].copy(), valid[::2, ::2].copy(), 8, 6)
    out = resize_points(xyz[::2, ::2], valid[::2, ::2], 8, 6)  # strided float64 views
    np.testing.assert_array_equal(out.xyz, ref.xyz)
    out_f = resize_points(np.asfortranarray(xyz), np.asfortranarray(valid.astype(np.uint8)), 8, 6)
    assert out_f.valid.all() and out_f.xyz.dtype == np.float32
