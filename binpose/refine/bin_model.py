"""The bin model that ICP aligns to a scan: a triangle mesh in the bin frame (mm).

Two sources, as in the bin dataset: the scene's own ``bin.stl`` (binary or ASCII STL), or,
when a scene has none, an *open box* of given outer dimensions with 15 mm walls and floor
(the bins of the dataset are about that thick). The bin frame is the dataset's: x along
the long side, y along the short side, z out of the opening; the box's outer bounds are
given in that frame.

Points are sampled from the mesh with numpy (area-weighted triangles, uniform barycentric
coordinates) rather than ``TriangleMesh.sample_points_uniformly``: open3d's sampler draws
from one process-wide random generator, so it is neither reproducible per call nor safe
from a server's thread pool; a per-call ``numpy.random.Generator`` is both.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from binpose.errors import ScanFormatError
from binpose.scans.stl import read_stl_vertices

__all__ = [
    "DEFAULT_BOX_BOUNDS_MM",
    "WALL_MM",
    "BinModel",
    "box_bin_model",
    "load_bin_model",
    "load_bin_model_cached",
    "sample_bin_model",
]

WALL_MM = 15.0
"""Wall and floor thickness of the box fallback (mm)."""

DEFAULT_BOX_BOUNDS_MM = ((-300.0, 300.0), (-200.0, 200.0), (-42.0, 68.0))
"""Outer bounds of the dataset's most common bin (the grey box), bin frame, mm."""


@dataclass(frozen=True)
class BinModel:
    """A bin mesh in the bin frame (mm); immutable, so it can be shared between threads.

    Attributes:
        vertices: (V, 3) float64 vertex positions, bin frame, mm.
        triangles: (F, 3) int64 vertex indices, counter-clockwise seen from outside.
        source: where it came from (``"box"`` or the STL path), for diagnostics.
        name: the bin's name where it has one: a catalogue bin's (``grey_box``,
            ``my_crate``), ``scene`` for a scene's ``bin.stl``, ``default`` for the box
            fallback; empty when unnamed.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    source: str = "box"
    name: str = ""

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(self.vertices, dtype=np.float64)
        f = np.ascontiguousarray(self.triangles, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
            raise ValueError(f"vertices must be (V >= 3, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) < 1:
            raise ValueError(f"triangles must be (F >= 1, 3), got {f.shape}")
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError("triangle indices out of range")
        v.setflags(write=False)
        f.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "triangles", f)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds ``[min, max]`` in the bin frame, mm."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def named(self, name: str, source: str | None = None) -> BinModel:
        """This mesh under another ``name`` (and ``source``); the arrays and the caches
        (:meth:`cache`) are shared."""
        out = BinModel(
            self.vertices, self.triangles, self.source if source is None else source, name
        )
        out.__dict__["_caches"] = self.__dict__.setdefault("_caches", {})
        return out

    def cache(self, name: str) -> dict:
        """A dictionary kept with this (immutable) mesh for what is derived from it once
        and reused by every scan: its symmetry invariance, ICP's model samples. Shared by
        the copies :meth:`named` makes."""
        caches: dict[str, dict] = self.__dict__.setdefault("_caches", {})
        return caches.setdefault(name, {})

    @property
    def info(self) -> dict[str, object]:
        """What every output says of the bin it used: ``name``, ``source`` and
        ``size_mm`` (outer length, width, height of the mesh's bounding box)."""
        return {
            "name": self.name or "unnamed",
            "source": self.source,
            "size_mm": [round(float(v), 1) for v in self.extent_mm],
        }

    @property
    def extent_mm(self) -> np.ndarray:
        """(3,) size of the bounding box along x, y, z (mm)."""
        b = self.bounds
        return b[1] - b[0]

    def invariant_under(self, rotations: np.ndarray, tol_mm: float = 0.05) -> bool:
        """Whether the mesh maps onto itself under every rotation (the bin frame's origin
        fixed): then a pose and its symmetric twins place the same surface, and refinement
        and verification need to try only one of them.

        Checked on 4,000 points sampled on the surface: each, rotated, must lie within
        ``tol_mm`` of the mesh (an isometry keeps the area, so the rotated surface is then
        the surface itself). The answer is kept per group on the (immutable) model.

        Args:
            rotations: (K, 3, 3) proper rotations in the bin frame (e.g. a
                :class:`~binpose.symmetry.SymmetryGroup`'s ``elements``).
            tol_mm: how far a rotated surface point may lie from the mesh, mm.
        """
        rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
        key = (rotations.round(9).tobytes(), float(tol_mm))
        cache = self.cache("invariance")
        if key not in cache:
            from binpose._deps import import_open3d

            o3d = import_open3d()
            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(
                o3d.core.Tensor(self.vertices.astype(np.float32)),
                o3d.core.Tensor(self.triangles.astype(np.uint32)),
            )
            points, _ = sample_bin_model(self, 4000, seed=0)
            worst = 0.0
            for S in rotations:
                query = o3d.core.Tensor((points @ S.T).astype(np.float32))
                worst = max(worst, float(scene.compute_distance(query).numpy().max()))
            cache[key] = worst <= tol_mm
        return cache[key]


def _quad(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> list[np.ndarray]:
    """Two triangles of the quad ``a b c d`` (counter-clockwise seen from its normal side)."""
    return [np.stack([a, b, c]), np.stack([a, c, d])]


def box_bin_model(
    bounds_mm: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    | np.ndarray = DEFAULT_BOX_BOUNDS_MM,
    wall_mm: float = WALL_MM,
) -> BinModel:
    """An open box (no lid) of the given outer bounds with walls and floor ``wall_mm`` thick.

    Surfaces: outer bottom, four outer walls, the top rim, four inner walls and the inner
    floor, each with outward-facing normals (away from the material).

    Args:
        bounds_mm: ``((x_min, x_max), (y_min, y_max), (z_min, z_max))`` outer bounds in
            the bin frame, mm; the opening is at ``z_max``.
        wall_mm: wall and floor thickness, mm; must leave an inside (``2 * wall`` smaller
            than the x and y extents, ``wall`` smaller than the height).

    Returns:
        The box as a :class:`BinModel`.
    """
    b = np.asarray(bounds_mm, dtype=np.float64)
    if b.shape != (3, 2) or not np.all(np.isfinite(b)) or np.any(b[:, 1] <= b[:, 0]):
        raise ValueError(f"bounds_mm must be ((x0, x1), (y0, y1), (z0, z1)) with x0 < x1, got {b}")
    w = float(wall_mm)
    (x0, x1), (y0, y1), (z0, z1) = b
    if not (0 < w and 2 * w < x1 - x0 and 2 * w < y1 - y0 and w < z1 - z0):
        raise ValueError(f"wall_mm={wall_mm} does not fit inside bounds {b.tolist()}")
    xi0, xi1, yi0, yi1, zf = x0 + w, x1 - w, y0 + w, y1 - w, z0 + w

    def p(x: float, y: float, z: float) -> np.ndarray:
        return np.array([x, y, z])

    tris: list[np.ndarray] = []
    # outer bottom (normal -z)
    tris += _quad(p(x0, y0, z0), p(x0, y1, z0), p(x1, y1, z0), p(x1, y0, z0))
    # outer walls: -y, +x, +y, -x
    tris += _quad(p(x0, y0, z0), p(x1, y0, z0), p(x1, y0, z1), p(x0, y0, z1))
    tris += _quad(p(x1, y0, z0), p(x1, y1, z0), p(x1, y1, z1), p(x1, y0, z1))
    tris += _quad(p(x1, y1, z0), p(x0, y1, z0), p(x0, y1, z1), p(x1, y1, z1))
    tris += _quad(p(x0, y1, z0), p(x0, y0, z0), p(x0, y0, z1), p(x0, y1, z1))
    # top rim (normal +z): four strips between the outer and the inner outline
    tris += _quad(p(x0, y0, z1), p(x1, y0, z1), p(xi1, yi0, z1), p(xi0, yi0, z1))
    tris += _quad(p(x1, y0, z1), p(x1, y1, z1), p(xi1, yi1, z1), p(xi1, yi0, z1))
    tris += _quad(p(x1, y1, z1), p(x0, y1, z1), p(xi0, yi1, z1), p(xi1, yi1, z1))
    tris += _quad(p(x0, y1, z1), p(x0, y0, z1), p(xi0, yi0, z1), p(xi0, yi1, z1))
    # inner walls (normals point into the cavity): +y at yi0, -x at xi1, -y at yi1, +x at xi0
    tris += _quad(p(xi0, yi0, zf), p(xi0, yi0, z1), p(xi1, yi0, z1), p(xi1, yi0, zf))
    tris += _quad(p(xi1, yi0, zf), p(xi1, yi0, z1), p(xi1, yi1, z1), p(xi1, yi1, zf))
    tris += _quad(p(xi1, yi1, zf), p(xi1, yi1, z1), p(xi0, yi1, z1), p(xi0, yi1, zf))
    tris += _quad(p(xi0, yi1, zf), p(xi0, yi1, z1), p(xi0, yi0, z1), p(xi0, yi0, zf))
    # inner floor (normal +z)
    tris += _quad(p(xi0, yi0, zf), p(xi1, yi0, zf), p(xi1, yi1, zf), p(xi0, yi1, zf))

    corners = np.stack(tris).reshape(-1, 3)
    return BinModel(
        vertices=corners,
        triangles=np.arange(len(corners)).reshape(-1, 3),
        source=f"box {b.tolist()} wall {w:g} mm",
    )


def load_bin_model(path: str | Path) -> BinModel:
    """Read a bin mesh (``bin.stl``, binary or ASCII, mm, bin frame).

    Uses :func:`binpose.scans.stl.read_stl_vertices`, which reports a truncated or corrupt
    file (open3d's reader silently returns an empty mesh).

    Raises:
        ScanFormatError: the file is missing, unreadable or holds no usable triangles.
    """

    path = Path(path)
    if not path.is_file():
        raise ScanFormatError(path, "bin model file not found")
    vertices = read_stl_vertices(path)
    if len(vertices) < 3 or len(vertices) % 3 or not np.all(np.isfinite(vertices)):
        raise ScanFormatError(path, "the bin model holds no usable triangles")
    triangles = np.arange(len(vertices), dtype=np.int64).reshape(-1, 3)
    return BinModel(vertices=vertices, triangles=triangles, source=str(path))


_CACHE: dict[tuple[str, int, int], BinModel] = {}
_CACHE_LOCK = threading.Lock()


def load_bin_model_cached(path: str | Path) -> BinModel:
    """:func:`load_bin_model`, cached by (resolved path, mtime, size); thread-safe.

    The cached :class:`BinModel` is immutable, so sharing it between calls is safe.
    """
    path = Path(path)
    try:
        st = path.stat()
    except OSError as exc:
        raise ScanFormatError(path, "bin model file not found") from exc
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
    if hit is not None:
        return hit
    model = load_bin_model(path)
    with _CACHE_LOCK:
        if len(_CACHE) > 64:
            _CACHE.clear()
        _CACHE[key] = model
    return model


def sample_bin_model(
    model: BinModel, n_points: int = 20000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Points and normals sampled uniformly (by area) on the bin model's surface.

    Args:
        model: the bin mesh.
        n_points: how many points to draw.
        seed: seed of the per-call random generator (reproducible, thread-safe).

    Returns:
        ``(points, normals)``: (n_points, 3) float64 in the bin frame (mm) and (n_points, 3)
        unit face normals (outward for a consistently wound mesh).
    """
    if n_points < 1:
        raise ValueError(f"n_points must be >= 1, got {n_points}")
    tri = model.vertices[model.triangles]  # (F, 3, 3)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    keep = area2 > 1e-12
    if not np.any(keep):
        raise ValueError(f"the bin model {model.source} has no triangle with a non-zero area")
    tri, cross, area2 = tri[keep], cross[keep], area2[keep]
    rng = np.random.default_rng(seed)
    face = rng.choice(len(tri), size=n_points, p=area2 / area2.sum())
    u, v = rng.random(n_points), rng.random(n_points)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = tri[face]
    points = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    normals = cross[face] / area2[face, None]
    return points, normals
