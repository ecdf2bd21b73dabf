"""Procedural surface textures of the benchmark object (deterministic for a seed).

A Voronoi mosaic like Blender's Voronoi texture node in "colour" mode: seed points on
the object's surface, each with a random colour; a surface point takes the colour of its
nearest seed in 3D (object frame), so cells continue across edges. Seeds are drawn
uniformly by area from a fixed generator seed, hence the same object every run.

Styles (the reference's three):

- ``voronoi``: the default coloured mosaic (datasets random, big-hole, many-holes).
- ``strong``: strongly coloured: every hue, neighbouring cells contrasting more (dataset
  textured).
- ``monochrome``: one flat colour; only shape and shading tell the pose.

Palettes (the cells' colours; the cell layout is the same under both for a seed):

- ``reference`` (the default): the colours of the reference's texture images
  (kiwaikiki/3Drot: ``blendre/blend.py`` maps its datasets to them,
  ``blendre/textury/pretty_voronoi.py`` draws such mosaics).
  ``voronoi`` is ``textury/cool_voronoi.png``: a 2-D Voronoi mosaic of random points
  coloured with matplotlib's "cool" colormap, sRGB (t, 1 - t, 1) from cyan (0, 1, 1) to
  magenta (1, 0, 1); its pixels are exactly cool(t) (the script's current version scales
  the lightness by 1.1, so the image predates that line). Here t is drawn uniformly per
  cell and looked up in matplotlib's 256-entry table, so the colours are
  (k/255, 1 - k/255, 1). Known differences: the cells here lie in 3D on the surface
  (about 150, see above), and the reference took t = the cell's region index / number of
  regions (scipy/qhull order), which correlates neighbouring cells' colours; ours are
  independent. ``strong`` is ``textury/voronoi.png`` (the "colorful" set): its ~175 cells'
  colours are what independent uniform sRGB channels give (each channel's quartiles
  about 0.2 / 0.5 / 0.77, channel correlations under 0.1, HSV saturation median 0.75 and
  value median 0.87, measured on the image), so each cell's sRGB is drawn uniformly in
  [0, 1]^3. ``monochrome`` is ``textury/lavender.png``: every pixel sRGB
  (139, 136, 248) / 255, a saturated lavender.
- ``random-hue``: binpose's first colours, kept bit for bit (the same generator draws,
  the same colours for a seed): ``voronoi`` random hues at moderate saturation
  (0.25..0.6) and value (0.55..0.9), ``strong`` random hues at high saturation
  (0.85..1) and a wide spread of value (0.25..1), ``monochrome`` a light warm grey sRGB
  (0.78, 0.72, 0.62). Its voronoi carries more colour information than the reference's
  cyan-magenta, which narrows the gap between the random and textured sets.

Colours are stored as linear RGB in [0, 1] (the renderer shades in linear light and
encodes sRGB at the end).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from binpose._deps import import_open3d
from synthetic.geometry import ObjectMesh

__all__ = [
    "TEXTURE_PALETTES",
    "TEXTURE_STYLES",
    "BakedTexture",
    "Texture",
    "bake_texture",
    "check_palette",
    "linear_to_srgb",
    "make_texture",
    "srgb_to_linear",
]

TEXTURE_STYLES = ("voronoi", "strong", "monochrome")
#: Colour palettes of the styles; the first is the default.
TEXTURE_PALETTES = ("reference", "random-hue")

#: Cells per object unit² of surface (about 150 cells on the object's ~84 units²).
DEFAULT_CELL_DENSITY = 1.8
#: Texels per object unit of the baked texture at the default 256 x 256 (a pixel spans
#: about 0.04 object units at the object, so a texel is about 0.4 pixel).
DEFAULT_TEXELS_PER_UNIT = 64
#: The random-hue monochrome object's colour (sRGB): a light warm grey.
MONOCHROME_SRGB = (0.78, 0.72, 0.62)
#: The reference's monochrome colour (sRGB), every pixel of its ``textury/lavender.png``.
LAVENDER_SRGB = (139 / 255, 136 / 255, 248 / 255)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] to linear light, (...) -> (...) float64."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear light in [0, 1] to sRGB-encoded values, (...) -> (...) float64.

    The inverse of :func:`srgb_to_linear` (no clipping, no quantisation).
    """
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def check_palette(palette: str) -> str:
    """``palette`` if it is one of :data:`TEXTURE_PALETTES`, else a ValueError naming it."""
    if palette not in TEXTURE_PALETTES:
        raise ValueError(f"unknown texture palette {palette!r}; choose one of {TEXTURE_PALETTES}")
    return palette


def _cool_srgb(t: np.ndarray) -> np.ndarray:
    """matplotlib's "cool" colormap (its 256-entry table), (N,) t in [0, 1] -> (N, 3) sRGB."""
    k = np.minimum(np.floor(np.asarray(t, dtype=np.float64) * 256), 255) / 255
    return np.stack([k, 1 - k, np.ones_like(k)], 1)


def _hsv_to_rgb(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """HSV in [0, 1] to RGB in [0, 1]; (N,) each -> (N, 3)."""
    i = np.floor(h * 6.0).astype(int) % 6
    f = h * 6.0 - np.floor(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    table = np.stack(
        [
            np.stack([v, t, p], 1),
            np.stack([q, v, p], 1),
            np.stack([p, v, t], 1),
            np.stack([p, q, v], 1),
            np.stack([t, p, v], 1),
            np.stack([v, p, q], 1),
        ]
    )
    return table[i, np.arange(len(h))]


@dataclass(frozen=True)
class Texture:
    """A Voronoi surface texture (a monochrome one has a single seed).

    Attributes:
        style: one of :data:`TEXTURE_STYLES`.
        seeds: (S, 3) float64 seed points on the surface (object frame).
        colors: (S, 3) float64 linear-RGB albedo of each cell.
        palette: the :data:`TEXTURE_PALETTES` entry it was made with by
            :func:`make_texture`; ``"custom"`` for colours given by hand.
    """

    style: str
    seeds: np.ndarray
    colors: np.ndarray
    palette: str = "custom"

    def albedo(self, points: np.ndarray) -> np.ndarray:
        """Linear-RGB albedo at surface points.

        Args:
            points: (N, 3) float points in the object frame.

        Returns:
            (N, 3) float32 albedo of the nearest seed's cell.
        """
        return self.colors.astype(np.float32)[self.nearest_seed(points)]

    def nearest_seed(self, points: np.ndarray) -> np.ndarray:
        """Index of the nearest seed (the Voronoi cell) of each point, exact.

        Uses open3d's nearest-neighbour search (a KD-tree in C++): about 40 times faster
        than a numpy brute force at the million texels of a baked texture.

        Args:
            points: (N, 3) float points in the object frame.

        Returns:
            (N,) int64 seed indices.
        """
        points = np.ascontiguousarray(np.asarray(points, dtype=np.float32).reshape(-1, 3))
        if len(self.seeds) == 1 or len(points) == 0:
            return np.zeros(len(points), dtype=np.int64)

        o3d = import_open3d()
        nns = o3d.core.nns.NearestNeighborSearch(
            o3d.core.Tensor(np.ascontiguousarray(self.seeds, dtype=np.float32))
        )
        nns.knn_index()
        idx, _ = nns.knn_search(o3d.core.Tensor(points), 1)
        return idx.numpy()[:, 0].astype(np.int64)


def _surface_points(mesh: ObjectMesh, rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) points uniform by area on the mesh surface."""
    areas = mesh.triangle_areas
    tri = rng.choice(len(areas), size=n, p=areas / areas.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    c = mesh.triangle_corners[tri]
    return c[:, 0] + u[:, None] * (c[:, 1] - c[:, 0]) + v[:, None] * (c[:, 2] - c[:, 0])


def make_texture(
    style: str,
    mesh: ObjectMesh,
    seed: int = 0,
    cell_density: float = DEFAULT_CELL_DENSITY,
    palette: str = "reference",
) -> Texture:
    """Build one of the three texture styles for ``mesh``.

    The seed points (the cells) depend on ``style``, ``seed`` and ``cell_density`` only,
    so the two palettes colour the same cells.

    Args:
        style: ``"voronoi"``, ``"strong"`` or ``"monochrome"``.
        mesh: the object surface the seeds are placed on.
        seed: generator seed; the same seed gives the same texture.
        cell_density: Voronoi cells per object unit² of surface.
        palette: ``"reference"`` (the reference's colours) or ``"random-hue"``
            (binpose's first colours); see the module docstring.

    Returns:
        The :class:`Texture`.

    Example:
        >>> from synthetic.geometry import object_mesh
        >>> make_texture("monochrome", object_mesh()).colors.shape
        (1, 3)
    """
    if style not in TEXTURE_STYLES:
        raise ValueError(f"unknown texture style {style!r}; choose one of {TEXTURE_STYLES}")
    check_palette(palette)
    if style == "monochrome":
        flat = LAVENDER_SRGB if palette == "reference" else MONOCHROME_SRGB
        return Texture(style, np.zeros((1, 3)), srgb_to_linear(np.array([flat])), palette)
    if cell_density <= 0:
        raise ValueError(f"cell_density must be positive, got {cell_density}")
    rng = np.random.default_rng([seed, TEXTURE_STYLES.index(style)])
    n = max(2, round(cell_density * float(mesh.triangle_areas.sum())))
    seeds = _surface_points(mesh, rng, n)
    hue = rng.random(n)  # the reference voronoi's colormap position t
    if style == "voronoi" and palette == "reference":
        srgb = _cool_srgb(hue)
    elif style == "voronoi":
        sat, val = rng.uniform(0.25, 0.6, n), rng.uniform(0.55, 0.9, n)
        srgb = _hsv_to_rgb(hue, sat, val)
    elif palette == "reference":  # strong: each cell's sRGB uniform in [0, 1]^3
        srgb = rng.random((n, 3))
    else:  # strong: saturated, and a wide spread of brightness between cells
        sat, val = rng.uniform(0.85, 1.0, n), rng.uniform(0.25, 1.0, n)
        srgb = _hsv_to_rgb(hue, sat, val)
    return Texture(style, seeds, srgb_to_linear(srgb), palette)


@dataclass(frozen=True)
class BakedTexture:
    """A texture sampled once on a texel grid over every face: O(1) lookups per pixel.

    Finding the nearest of ~150 seeds for every pixel costs more than the ray casting, so
    the cell index is precomputed (exactly, at each texel centre) on a regular grid over
    each of the mesh's axis-aligned rectangles; rendering then only gathers.

    Attributes:
        texture: the exact texture it was baked from.
        texels_per_unit: grid resolution.
        axes: (F, 3) int the face's normal axis, then its two in-plane axes (u, v).
        origin: (F, 2) float64 the face's minimum (u, v) corner.
        shape: (F, 2) int texels along u and v.
        offset: (F,) int start of each face in ``cells``.
        cells: (sum nu·nv,) int16 seed index per texel.
        face_of_triangle: (T,) int face index of each mesh triangle.
    """

    texture: Texture
    texels_per_unit: float
    axes: np.ndarray
    origin: np.ndarray
    shape: np.ndarray
    offset: np.ndarray
    cells: np.ndarray
    face_of_triangle: np.ndarray

    def albedo(self, points: np.ndarray, triangle_ids: np.ndarray) -> np.ndarray:
        """Linear-RGB albedo at surface points.

        Args:
            points: (N, 3) float hit points in the object frame.
            triangle_ids: (N,) int mesh triangle each point lies on.

        Returns:
            (N, 3) float32 albedo.
        """
        colors = self.texture.colors.astype(np.float32)
        if len(colors) == 1:
            return np.broadcast_to(colors[0], (len(points), 3)).copy()
        f = self.face_of_triangle[triangle_ids]
        rows = np.arange(len(f))
        ax = self.axes[f]
        pu = (points[rows, ax[:, 1]] - self.origin[f, 0]) * self.texels_per_unit
        pv = (points[rows, ax[:, 2]] - self.origin[f, 1]) * self.texels_per_unit
        iu = np.clip(pu.astype(np.int64), 0, self.shape[f, 0] - 1)
        iv = np.clip(pv.astype(np.int64), 0, self.shape[f, 1] - 1)
        return colors[self.cells[self.offset[f] + iu * self.shape[f, 1] + iv]]


def bake_texture(
    texture: Texture, mesh: ObjectMesh, texels_per_unit: float = DEFAULT_TEXELS_PER_UNIT
) -> BakedTexture:
    """Sample ``texture`` on a texel grid over each axis-aligned face of ``mesh``.

    Args:
        texture: the texture.
        mesh: the object surface; every face must be an axis-aligned rectangle.
        texels_per_unit: grid resolution (texels per object unit).

    Returns:
        The :class:`BakedTexture`.
    """
    if texels_per_unit <= 0:
        raise ValueError(f"texels_per_unit must be positive, got {texels_per_unit}")
    n_faces = int(mesh.face_ids.max()) + 1
    axes = np.zeros((n_faces, 3), dtype=np.int64)
    origin = np.zeros((n_faces, 2))
    shape = np.ones((n_faces, 2), dtype=np.int64)
    centres: list[np.ndarray] = []
    for f in range(n_faces):
        tri = mesh.triangles[mesh.face_ids == f]
        pts = mesh.vertices[np.unique(tri)]
        normal_axis = int(np.argmax(np.abs(mesh.normals[mesh.face_ids == f][0])))
        u_axis, v_axis = [a for a in range(3) if a != normal_axis]
        lo, hi = pts.min(0), pts.max(0)
        axes[f] = (normal_axis, u_axis, v_axis)
        origin[f] = (lo[u_axis], lo[v_axis])
        nu = max(1, int(np.ceil((hi[u_axis] - lo[u_axis]) * texels_per_unit)))
        nv = max(1, int(np.ceil((hi[v_axis] - lo[v_axis]) * texels_per_unit)))
        shape[f] = (nu, nv)
        uu, vv = np.meshgrid(
            lo[u_axis] + (np.arange(nu) + 0.5) / texels_per_unit,
            lo[v_axis] + (np.arange(nv) + 0.5) / texels_per_unit,
            indexing="ij",
        )
        c = np.empty((nu * nv, 3))
        c[:, normal_axis] = lo[normal_axis]
        c[:, u_axis], c[:, v_axis] = uu.ravel(), vv.ravel()
        centres.append(c)
    offset = np.concatenate([[0], np.cumsum(shape[:, 0] * shape[:, 1])[:-1]])
    cells = texture.nearest_seed(np.concatenate(centres)).astype(np.int16)
    return BakedTexture(
        texture=texture,
        texels_per_unit=float(texels_per_unit),
        axes=axes,
        origin=origin,
        shape=shape,
        offset=offset,
        cells=cells,
        face_of_triangle=mesh.face_ids.astype(np.int64),
    )
