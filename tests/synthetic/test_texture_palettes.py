"""Texture palettes: the reference's colours (default) and binpose's first (random-hue)."""

from __future__ import annotations

import colorsys
import json

import numpy as np
import pytest

from binpose._deps import import_cv2
from synthetic.cli import main
from synthetic.generate import GenerateSettings, generate_dataset
from synthetic.geometry import object_mesh
from synthetic.render import CubeRenderer
from synthetic.sampling import euler_xyz_to_rotmat
from synthetic.storage import DatasetFormatError, image_path, read_labels
from synthetic.textures import (
    TEXTURE_PALETTES,
    TEXTURE_STYLES,
    _surface_points,
    linear_to_srgb,
    make_texture,
    srgb_to_linear,
)

SIZE = 32
R_TEST = euler_xyz_to_rotmat(np.radians([30.0, -45.0, 60.0]))


@pytest.fixture(scope="module")
def mesh():
    return object_mesh()


def _cell_draws(mesh, style: str, seed: int) -> tuple[np.random.Generator, np.ndarray, int]:
    """The texture's generator after its seed points, the seed points, and their count."""
    rng = np.random.default_rng([seed, TEXTURE_STYLES.index(style)])
    n = round(1.8 * float(mesh.triangle_areas.sum()))
    return rng, _surface_points(mesh, rng, n), n


def test_palettes_and_default():
    assert TEXTURE_PALETTES == ("reference", "random-hue")
    assert make_texture("voronoi", object_mesh()).palette == "reference"
    assert CubeRenderer("voronoi", 8).palette == "reference"
    assert GenerateSettings().palette == "reference"


def test_srgb_round_trip():
    x = np.linspace(0.0, 1.0, 1001)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(srgb_to_linear(linear_to_srgb(x)), x, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_reference_voronoi_lies_on_the_cool_colormap(mesh, seed):
    tex = make_texture("voronoi", mesh, seed=seed)
    srgb = linear_to_srgb(tex.colors)
    np.testing.assert_allclose(srgb[:, 0] + srgb[:, 1], 1.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(srgb[:, 2], 1.0, rtol=0, atol=1e-9)
    # The 8-bit steps of matplotlib's 256-entry table, spread from cyan to magenta.
    np.testing.assert_allclose(srgb[:, 0] * 255, np.round(srgb[:, 0] * 255), atol=1e-9)
    assert srgb[:, 0].min() < 0.05 and srgb[:, 0].max() > 0.95
    # matplotlib itself as the oracle, at the cell's t (the first draw after the seeds).
    matplotlib = pytest.importorskip("matplotlib")
    rng, _, n = _cell_draws(mesh, "voronoi", seed)
    cool = matplotlib.colormaps["cool"](rng.random(n))[:, :3]
    np.testing.assert_allclose(srgb, cool, rtol=0, atol=1e-9)


def test_reference_monochrome_is_lavender(mesh):
    tex = make_texture("monochrome", mesh)
    assert tex.colors.shape == (1, 3)
    np.testing.assert_allclose(linear_to_srgb(tex.colors) * 255, [[139, 136, 248]], atol=1e-9)
    np.testing.assert_array_equal(tex.colors, srgb_to_linear(np.array([[139, 136, 248]]) / 255))


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("style", ["voronoi", "strong"])
def test_random_hue_keeps_the_first_colours(mesh, style, seed):
    """The first formula, recomputed with colorsys: the same draws give the same colours."""
    tex = make_texture(style, mesh, seed=seed, palette="random-hue")
    rng, seeds, n = _cell_draws(mesh, style, seed)
    hue = rng.random(n)
    lo_s, hi_s, lo_v, hi_v = (0.25, 0.6, 0.55, 0.9) if style == "voronoi" else (0.85, 1, 0.25, 1)
    sat, val = rng.uniform(lo_s, hi_s, n), rng.uniform(lo_v, hi_v, n)
    rgb = np.array([colorsys.hsv_to_rgb(*hsv) for hsv in zip(hue, sat, val, strict=True)])
    np.testing.assert_array_equal(tex.seeds, seeds)
    np.testing.assert_allclose(tex.colors, srgb_to_linear(rgb), rtol=0, atol=1e-12)
    assert tex.palette == "random-hue"


def test_random_hue_values_pinned(mesh):
    """Values printed by the code before palettes existed (seed 0)."""
    first = make_texture("voronoi", mesh, palette="random-hue").colors[0]
    np.testing.assert_allclose(
        first, [0.12255233247285259, 0.4204234025477727, 0.21415584309464344], rtol=0, atol=1e-15
    )
    mono = make_texture("monochrome", mesh, palette="random-hue").colors
    np.testing.assert_array_equal(mono, srgb_to_linear(np.array([[0.78, 0.72, 0.62]])))


@pytest.mark.parametrize("seed", [0, 3])
def test_palettes_colour_the_same_cells(mesh, seed):
    for style in TEXTURE_STYLES:
        ref = make_texture(style, mesh, seed=seed)
        old = make_texture(style, mesh, seed=seed, palette="random-hue")
        np.testing.assert_array_equal(ref.seeds, old.seeds)
        assert not np.allclose(ref.colors, old.colors)


def test_unknown_palette_is_refused(mesh, tmp_path):
    with pytest.raises(ValueError, match=r"unknown texture palette 'sepia'.*random-hue"):
        make_texture("voronoi", mesh, palette="sepia")
    with pytest.raises(ValueError, match="'sepia'"):
        make_texture("monochrome", mesh, palette="sepia")
    with pytest.raises(ValueError, match="'sepia'"):
        CubeRenderer("voronoi", 8, palette="sepia")
    with pytest.raises(ValueError, match="'sepia'"):
        generate_dataset(tmp_path / "d", GenerateSettings(palette="sepia"), progress=False)
    assert not (tmp_path / "d").exists()  # refused before writing anything


def test_renders_per_palette_differ_and_repeat():
    ref = CubeRenderer("voronoi", SIZE).render(R_TEST)
    np.testing.assert_array_equal(ref, CubeRenderer("voronoi", SIZE).render(R_TEST))
    old = CubeRenderer("voronoi", SIZE, palette="random-hue").render(R_TEST)
    np.testing.assert_array_equal(
        old, CubeRenderer("voronoi", SIZE, palette="random-hue").render(R_TEST)
    )
    obj = (ref != ref[0, 0]).any(-1)
    assert obj.mean() > 0.05 and (ref[obj] != old[obj]).any(-1).mean() > 0.5
    # Shading scales the channels alike: cool colours keep blue the largest channel.
    px, px_old = ref[obj].astype(int), old[obj].astype(int)
    assert (px[:, 2] >= px[:, :2].max(1)).all()
    assert not (px_old[:, 2] >= px_old[:, :2].max(1)).all()
    mono = CubeRenderer("monochrome", SIZE).render(R_TEST)[obj].astype(int)
    assert (mono[:, 2] > mono[:, 0]).all() and (mono[:, 0] >= mono[:, 1]).all()
    strong = CubeRenderer("strong", SIZE).render(R_TEST)
    np.testing.assert_array_equal(strong, CubeRenderer("strong", SIZE).render(R_TEST))
    assert (strong != CubeRenderer("strong", SIZE, palette="random-hue").render(R_TEST)).any()


@pytest.mark.parametrize("seed", [0, 5])
def test_reference_strong_is_uniform_srgb(mesh, seed):
    # the reference's colorful image: independent uniform sRGB channels per cell
    srgb = linear_to_srgb(make_texture("strong", mesh, seed=seed).colors)
    assert srgb.min() >= 0.0 and srgb.max() <= 1.0 + 1e-12
    assert np.all(np.abs(srgb.mean(0) - 0.5) < 0.1)  # ~150 cells: the mean within 0.1
    assert np.all(np.abs(np.corrcoef(srgb.T)[np.triu_indices(3, 1)]) < 0.3)
    # random-hue's strong is saturated (HSV saturation >= 0.85); the reference's is not
    old = linear_to_srgb(make_texture("strong", mesh, seed=seed, palette="random-hue").colors)
    sat = lambda c: 1 - c.min(1) / c.max(1)  # noqa: E731
    assert sat(old).min() >= 0.85 - 1e-9 and np.median(sat(srgb)) < 0.85


def test_renderer_takes_the_palette_of_a_given_texture(mesh):
    tex = make_texture("voronoi", mesh, palette="random-hue")
    assert CubeRenderer(tex, 8).palette == "random-hue"


def test_cli_palette_option(tmp_path, capsys):
    out = tmp_path / "one.png"
    args = ["render", "--rotation", "30", "-45", "60", "--size", str(SIZE), "--out", str(out)]
    assert main([*args, "--palette", "random-hue"]) == 0
    img = import_cv2().imread(str(out))[..., ::-1]
    expected = CubeRenderer("voronoi", SIZE, palette="random-hue").render(R_TEST)
    np.testing.assert_array_equal(img, expected)
    assert "palette random-hue" in capsys.readouterr().out

    sheets = {}
    for palette in TEXTURE_PALETTES:
        path = tmp_path / f"sheet-{palette}.png"
        cmd = ["contact-sheet", "--out", str(path), "--columns", "1", "--size", "24"]
        assert main([*cmd, "--antialias", "1", "--palette", palette]) == 0
        sheets[palette] = import_cv2().imread(str(path))
    rows = {p: (s[4:28], s[32:56]) for p, s in sheets.items()}  # voronoi, strong tiles
    assert (rows["reference"][0] != rows["random-hue"][0]).any()
    assert (rows["reference"][1] != rows["random-hue"][1]).any()

    for command in ("render", "generate", "contact-sheet"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = capsys.readouterr().out
        assert "--palette {reference,random-hue}" in text and "(default: reference)" in text


def test_generate_refuses_the_other_palette_and_reads_old_manifests(tmp_path, capsys):
    out = tmp_path / "mono"
    cmd = ["generate", "--dataset", "monochrome", "--out", str(out), "--scale", "0.004"]
    cmd += ["--size", "16", "--workers", "1", "--no-plot"]
    assert main([*cmd, "--palette", "random-hue"]) == 0
    manifest_path = out / "dataset.json"
    manifest = json.loads(manifest_path.read_text())
    assert manifest["settings"]["palette"] == "random-hue"
    _, R = read_labels(out / "train.csv")
    img = import_cv2().imread(str(image_path(out, "train", 0)))[..., ::-1]
    renderer = CubeRenderer("monochrome", 16, palette="random-hue")
    np.testing.assert_array_equal(img, renderer.render(R[0]))
    capsys.readouterr()

    assert main(cmd) == 2  # the default palette is reference
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(out) in err
    assert "palette: 'random-hue' there, 'reference' asked" in err
    assert "--palette random-hue to complete it" in err

    # A manifest written before palettes existed: its images are random-hue.
    del manifest["settings"]["palette"]
    manifest_path.write_text(json.dumps(manifest))
    settings = GenerateSettings("monochrome", scale=0.004, size=16)
    with pytest.raises(DatasetFormatError, match="palette: 'random-hue' there, 'reference' asked"):
        generate_dataset(out, settings, workers=1, progress=False, plot=False)
    resumed = generate_dataset(
        out,
        GenerateSettings("monochrome", scale=0.004, size=16, palette="random-hue"),
        workers=1,
        progress=False,
        plot=False,
    )
    assert resumed["images"] == {"total": 44, "rendered_now": 0, "already_present": 44}
    # Another difference as well: no palette hint, since --palette alone would not do.
    with pytest.raises(DatasetFormatError, match="size: 16 there, 24 asked") as info:
        generate_dataset(out, GenerateSettings("monochrome", scale=0.004, size=24))
    assert "to complete it" not in str(info.value)


def test_docstring_examples_run():
    import doctest

    import synthetic.textures

    assert doctest.testmod(synthetic.textures).failed == 0
