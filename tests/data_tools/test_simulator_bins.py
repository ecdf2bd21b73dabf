"""Bin meshes: real open boxes with walls, the reference size classes, readable STL."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from binpose._deps import import_open3d
from binpose.errors import BinposeError
from binpose.scans.stl import read_stl_bounds
from data_tools.simulator import (
    BIN_CLASSES,
    BinSpec,
    bin_corners,
    box_mesh,
    make_bin_mesh,
    prism_mesh,
    sample_bin_spec,
    write_bin_stl,
)


def signed_volume(mesh) -> float:
    """Volume enclosed by a closed mesh (divergence theorem; > 0 for outward windings)."""
    a, b, c = (mesh.vertices[mesh.triangles[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def test_box_and_prism_are_outward_closed_solids():
    box = box_mesh((-1, -2, -3), (1, 2, 3))
    assert signed_volume(box) == pytest.approx(2 * 4 * 6)
    prism = prism_mesh(10.0, 5.0, sides=64)
    # regular 64-gon area: n/2 r^2 sin(2 pi / n)
    assert signed_volume(prism) == pytest.approx(32 * 100 * np.sin(2 * np.pi / 64) * 5.0)
    n = box.face_normals()
    centres = box.vertices[box.triangles].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", n, centres) > 0)  # every normal points away


# the reference table (outer box, mm)
REFERENCE_BOUNDS = {
    "grey_box": ((-300, -200, -42), (300, 200, 68)),
    "small_white_basket": ((-192, -143, -75), (192, 143, 95)),
    "large_wooden_box": ((-355, -175, -130), (355, 175, 160)),
    "golden_bin": ((-234, -182, -93), (236, 182, 77)),
    "small_grey_basket": ((-175, -130, -101), (175, 130, 119)),
    "carton": ((-236, -208, -52), (236, 208, 48)),
}


@pytest.mark.parametrize("name", sorted(BIN_CLASSES))
def test_bin_classes_have_the_reference_outer_box(name):
    mesh = make_bin_mesh(BIN_CLASSES[name])
    lo, hi = mesh.bounds
    np.testing.assert_array_equal(lo, REFERENCE_BOUNDS[name][0])
    np.testing.assert_array_equal(hi, REFERENCE_BOUNDS[name][1])


@pytest.mark.parametrize("name", sorted(BIN_CLASSES))
def test_bin_is_an_open_box_with_walls(name):
    spec = BIN_CLASSES[name]
    mesh = make_bin_mesh(spec)
    lo, hi = spec.bounds
    outer = float(np.prod(hi - lo))
    vol = signed_volume(mesh)
    # a hollow shell: far less material than the outer box, far more than a single wall
    assert 0.05 * outer < vol < 0.5 * outer
    # looking down the axis from above, a ray meets the inner floor, not the rim
    o3d = import_open3d()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh.to_open3d()))
    rays = np.array([[0, 0, 1000, 0, 0, -1], [0, 0, -1000, 0, 0, 1]], dtype=np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    assert 1000 - t[0] == pytest.approx(spec.z_min + spec.floor, abs=1e-3)  # inner floor
    assert t[1] - 1000 == pytest.approx(spec.z_min, abs=1e-3)  # outer bottom
    # a ray down just inside the long wall meets the inner floor; just outside it, the rim
    y_in = spec.y_half - spec.rim_width - spec.wall - 1.0
    ans = scene.cast_rays(o3d.core.Tensor(np.array([[0, y_in, 1000, 0, 0, -1]], np.float32)))
    assert 1000 - ans["t_hit"].numpy()[0] == pytest.approx(spec.z_min + spec.floor, abs=1e-3)


def test_handle_cut_outs_are_holes():
    spec = BIN_CLASSES["grey_box"]
    assert spec.handle_width > 0
    mesh = make_bin_mesh(spec)
    no_handle = make_bin_mesh(dataclasses.replace(spec, handle_width=0.0, handle_height=0.0))
    wall = spec.wall
    hole = spec.handle_width * spec.handle_height * wall
    assert signed_volume(no_handle) - signed_volume(mesh) == pytest.approx(2 * hole)
    # a horizontal ray along x through the handles' middle passes both short walls; one
    # beside the hole meets the outer face of the wall (set back by the rim)
    o3d = import_open3d()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh.to_open3d()))
    z_mid = spec.z_max - spec.rim_height - 12.0 - spec.handle_height / 2
    y_off = spec.handle_width / 2 + 5.0
    rays = np.array([[1000, 0, z_mid, -1, 0, 0], [1000, y_off, z_mid, -1, 0, 0]], np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    assert np.isinf(t[0])
    assert 1000 - t[1] == pytest.approx(spec.x_max - spec.rim_width, abs=1e-3)


def test_corners_are_the_bounding_box():
    spec = BIN_CLASSES["golden_bin"]
    c = bin_corners(spec)
    assert c.shape == (8, 3)
    lo, hi = spec.bounds
    assert len({tuple(r) for r in c}) == 8
    np.testing.assert_array_equal(c.min(axis=0), lo)
    np.testing.assert_array_equal(c.max(axis=0), hi)


def test_sampled_sizes_stay_near_the_class():
    rng = np.random.default_rng(3)
    for _ in range(50):
        spec = sample_bin_spec(rng, "large_wooden_box", jitter=0.1)
        base = BIN_CLASSES["large_wooden_box"]
        assert 0.89 <= spec.x_max / base.x_max <= 1.11
        assert 0.89 <= spec.y_half / base.y_half <= 1.11
        assert 0.89 <= (spec.z_max - spec.z_min) / (base.z_max - base.z_min) <= 1.11
        make_bin_mesh(spec)  # every sample is a buildable bin
    assert sample_bin_spec(rng, "carton", jitter=0.0) == BIN_CLASSES["carton"]
    with pytest.raises(BinposeError, match="unknown bin class"):
        sample_bin_spec(rng, "teapot")


def test_impossible_bins_are_refused():
    with pytest.raises(ValueError, match="no cavity"):
        BinSpec("thin", -20, 20, 10, 0, 50, wall=15)
    with pytest.raises(ValueError, match="handle"):
        BinSpec("h", -300, 300, 200, -42, 68, handle_width=500, handle_height=20)


def test_stl_is_binary_readable_and_has_the_bounds(tmp_path):
    spec = sample_bin_spec(np.random.default_rng(0), "small_grey_basket")
    mesh = make_bin_mesh(spec)
    path = write_bin_stl(mesh, tmp_path / "scene" / "bin.stl")
    raw = path.read_bytes()
    n = int(np.frombuffer(raw, "<u4", count=1, offset=80)[0])
    assert n == len(mesh.triangles) and len(raw) == 84 + 50 * n  # binary STL
    lo, hi = read_stl_bounds(path)  # the reader binpose's data check uses
    np.testing.assert_allclose(lo, spec.bounds[0], atol=1e-3)
    np.testing.assert_allclose(hi, spec.bounds[1], atol=1e-3)
    o3d = import_open3d()
    back = o3d.io.read_triangle_mesh(str(path))
    assert len(back.triangles) == len(mesh.triangles)
    bb = back.get_axis_aligned_bounding_box()
    np.testing.assert_allclose(bb.min_bound, spec.bounds[0], atol=1e-3)
    assert not list(tmp_path.joinpath("scene").glob(".*tmp*"))  # no temp file left
