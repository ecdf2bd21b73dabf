"""The renderer: determinism, rotation dependence, the rebuild twin, textures and camera."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from synthetic.geometry import object_mesh
from synthetic.render import BLENDER_HFOV_DEG, CameraSpec, CubeRenderer, render_rebuild
from synthetic.sampling import euler_xyz_to_rotmat, sample_euler_xyz
from synthetic.textures import bake_texture, make_texture

SIZE = 64


@pytest.fixture(scope="module")
def renderer():
    return CubeRenderer("voronoi", SIZE)


@pytest.fixture(scope="module")
def rotations():
    return sample_euler_xyz(np.random.default_rng(11), 6)


def test_blender_camera_field_of_view():
    assert BLENDER_HFOV_DEG == pytest.approx(39.5978, abs=1e-3)
    d = CameraSpec().ray_directions(4, 4)
    assert d.shape == (4, 4, 3)
    # Row 0 is the top (+z), column 0 the left (-x); the view axis is +y.
    assert d[0, 0, 2] > 0 and d[0, 0, 0] < 0 and np.all(d[..., 1] == 1)
    edge = CameraSpec().ray_directions(2000, 2)[1, -1]  # the fit is across the larger side
    assert np.degrees(np.arctan2(edge[0], edge[1])) == pytest.approx(BLENDER_HFOV_DEG / 2, abs=0.01)


def test_image_shape_and_background(renderer):
    img = renderer.render(np.eye(3))
    assert img.shape == (SIZE, SIZE, 3) and img.dtype == np.uint8
    bg = np.round(np.array(renderer.light.background_srgb) * 255)
    np.testing.assert_array_equal(img[0, 0], bg)  # corners are background
    object_px = (img != bg).any(-1)
    assert 0.05 < object_px.mean() < 0.6
    # The object at identity: box 1 is centred on the optical axis.
    assert object_px[SIZE // 2, SIZE // 2]
    other = CubeRenderer("voronoi", 40, height=24).render(np.eye(3))
    assert other.shape == (24, 40, 3)


def test_rendering_is_deterministic(renderer, rotations):
    again = CubeRenderer("voronoi", SIZE)
    for R in rotations[:3]:
        np.testing.assert_array_equal(renderer.render(R), again.render(R))


def test_images_differ_between_rotations(renderer, rotations):
    imgs = [renderer.render(R).astype(int) for R in rotations]
    for i in range(len(imgs)):
        for j in range(i):
            assert (np.abs(imgs[i] - imgs[j]).max(-1) > 10).mean() > 0.02
    # Even a small turn changes the image.
    small = euler_xyz_to_rotmat(np.radians([2.0, 0, 0])) @ rotations[0]
    assert (renderer.render(small) != renderer.render(rotations[0])).any(-1).mean() > 0.005


def test_fast_path_equals_the_scene_rebuild_baseline(renderer, rotations):
    """Rotating the rays into the object frame gives the image of rotating the object."""
    for R in rotations:
        fast, slow = renderer.render(R).astype(int), render_rebuild(renderer, R).astype(int)
        differ = np.abs(fast - slow).max(-1) > 2
        assert differ.mean() < 0.002  # a silhouette pixel or two from float rounding


def test_shading_depends_on_the_light(rotations):
    lit = CubeRenderer("monochrome", SIZE)
    dark = CubeRenderer("monochrome", SIZE, light=type(lit.light)(strength=0.0))
    a, b = lit.render(rotations[0]).astype(int), dark.render(rotations[0]).astype(int)
    obj = (a != a[0, 0]).any(-1)
    assert (a[obj] >= b[obj]).all() and (a[obj] - b[obj]).mean() > 30
    # Ambient only: every visible face has the same colour, so very few distinct colours.
    assert len(np.unique(b[obj], axis=0)) <= 3
    # Shadows: turning them off only ever brightens.
    no_shadow = CubeRenderer("monochrome", SIZE, light=type(lit.light)(shadows=False)).render(
        rotations[0]
    )
    assert (no_shadow.astype(int) >= a - 1).all()


def test_texture_styles(rotations):
    """The random-hue palette's styles (tests/synthetic/test_texture_palettes.py: reference)."""
    R = rotations[1]
    styles = ("voronoi", "strong", "monochrome")
    imgs = {s: CubeRenderer(s, SIZE, palette="random-hue").render(R) for s in styles}
    bg = imgs["voronoi"][0, 0]
    obj = (imgs["monochrome"] != bg).any(-1)
    # Shading changes brightness pixel by pixel; only the textures change the hue.
    chroma = {}
    for s, im in imgs.items():
        px = im[obj].astype(float) + 1.0
        chroma[s] = (px / px.sum(1, keepdims=True)).std(0).max()
    assert chroma["monochrome"] < 0.02 < 0.05 < chroma["voronoi"] < chroma["strong"]
    sat = {}
    for s, im in imgs.items():
        px = im[obj].astype(float)
        sat[s] = ((px.max(1) - px.min(1)) / np.maximum(px.max(1), 1)).mean()
    assert sat["strong"] > sat["voronoi"] + 0.2 > sat["monochrome"] + 0.2
    with pytest.raises(ValueError, match="unknown texture"):
        CubeRenderer("plaid", SIZE)


def test_texture_is_nearest_seed_and_deterministic():
    mesh = object_mesh()
    tex = make_texture("voronoi", mesh, seed=0)
    again, other = make_texture("voronoi", mesh, seed=0), make_texture("voronoi", mesh, seed=1)
    np.testing.assert_array_equal(tex.seeds, again.seeds)
    np.testing.assert_array_equal(tex.colors, again.colors)
    assert not np.allclose(tex.seeds, other.seeds)
    assert 100 < len(tex.seeds) < 250
    pts = np.random.default_rng(0).uniform(-1, 5, size=(5000, 3))
    np.testing.assert_array_equal(tex.nearest_seed(pts), cKDTree(tex.seeds).query(pts)[1])
    # The baked lookup agrees with the exact cell away from cell borders.
    baked = bake_texture(tex, mesh, texels_per_unit=64)
    tri = np.repeat(np.arange(len(mesh.triangles)), 200)
    c = mesh.triangle_corners[tri]
    uv = np.random.default_rng(1).random((len(tri), 2))
    uv[uv.sum(1) > 1] = 1 - uv[uv.sum(1) > 1]
    p = c[:, 0] + uv[:, :1] * (c[:, 1] - c[:, 0]) + uv[:, 1:] * (c[:, 2] - c[:, 0])
    agree = (baked.albedo(p.astype(np.float32), tri) == tex.albedo(p)).all(1)
    assert agree.mean() > 0.97


def test_bad_rotation_is_rejected(renderer):
    with pytest.raises(ValueError, match="not a proper rotation"):
        renderer.render(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        renderer.render(np.eye(4))
