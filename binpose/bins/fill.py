"""How full a bin is: the fill level of a posed bin from the scan's points.

A cell needs to know when a bin is empty or overfilled. Given the bin's pose and mesh,
the measured points are moved into the bin frame and those above the bin's **floor
region** are kept: where the mesh, seen straight down its z axis, shows its inner floor
(:func:`cavity_of`, a top-down ray cast of the mesh, cached per mesh). Their height
above the inner floor, as a share of the inner depth (rim plane minus inner floor), is
the fill; the reported level is its median (0 for an empty bin, 1 at the rim).

- ``empty``: the top of fewer than :attr:`FillConfig.empty_share` of the floor region's
  cells (seen in the scan) stands more than :attr:`FillConfig.empty_mm` above the floor;
- ``overfilled``: the top of more than :attr:`FillConfig.overfill_share` of them stands
  more than :attr:`FillConfig.overfill_mm` above the rim plane;
- ``grid``: the level per cell of a rows x columns grid over the floor region (x along
  the rows' columns, the bin's long side; None where a cell has too few points).

The same function scores the simulator's truth (a top-down height map of the scene's
contents, :func:`fill_from_points` on those samples), so both sides use one definition.
Fewer than :attr:`FillConfig.min_points` points over the floor region: the level is
unknown (None) and so are the flags.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from binpose._deps import import_open3d
from binpose.refine.bin_model import BinModel
from binpose.scans.pinhole import fit_pinhole

__all__ = [
    "DEFAULT_GRID",
    "MAX_GRID",
    "Cavity",
    "FillConfig",
    "FillLevel",
    "cavity_of",
    "check_grid",
    "fill_from_points",
    "fill_level",
    "parse_grid",
]

DEFAULT_GRID = (3, 3)
MAX_GRID = 10
CAVITY_STEP_MM = 4.0
"""Spacing of the top-down ray grid that finds a mesh's floor region, mm."""


@dataclass(frozen=True)
class FillConfig:
    """Thresholds of the fill flags (mm and shares of the floor region's points)."""

    empty_mm: float = 15.0
    empty_share: float = 0.005
    overfill_mm: float = 20.0
    overfill_share: float = 0.02
    margin_mm: float = 8.0
    cell_mm: float = 20.0
    min_points: int = 50
    min_cells: int = 5
    grid_min_cells: int = 2


@dataclass(frozen=True)
class Cavity:
    """A bin's floor region in its own frame (mm).

    Attributes:
        x_range, y_range: the rectangle (bin frame, mm) of the floor region, the mesh's
            walls ``margin`` left out.
        floor_z: the inner floor's height (bin frame z, mm).
        rim_z: the rim plane (the mesh's top), mm.
        mask: (Ny, Nx) bool, which top-down grid cells show the floor.
        x0, y0, step: the grid's origin and spacing (mm): cell (j, i) centres at
            ``(x0 + i * step, y0 + j * step)``.
    """

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    floor_z: float
    rim_z: float
    mask: np.ndarray
    x0: float
    y0: float
    step: float

    @property
    def depth_mm(self) -> float:
        return self.rim_z - self.floor_z

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: which bin-frame points (N, 2) lie over the floor region."""
        i = np.round((xy[:, 0] - self.x0) / self.step).astype(np.int64)
        j = np.round((xy[:, 1] - self.y0) / self.step).astype(np.int64)
        ny, nx = self.mask.shape
        ok = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        out = np.zeros(len(xy), dtype=bool)
        out[ok] = self.mask[j[ok], i[ok]]
        return out


_CAVITIES: dict[tuple[Any, ...], Cavity] = {}
_LOCK = threading.Lock()


def _key(model: BinModel, margin_mm: float) -> tuple[Any, ...]:
    v = model.vertices
    return (len(v), len(model.triangles), float(v.sum()), float((v * v).sum()), margin_mm)


def cavity_of(model: BinModel, margin_mm: float = FillConfig.margin_mm) -> Cavity:
    """The floor region of ``model`` (cached per mesh): rays cast straight down its z axis
    on a :data:`CAVITY_STEP_MM` grid; the inner floor is the median first-hit height of
    the cells whose first hit lies in the lower three quarters of the mesh, its cells
    (those within 2 mm of it, eroded by ``margin_mm``) the region.

    Raises:
        ValueError: the mesh shows no floor seen from above (not an open bin).
    """
    key = _key(model, margin_mm)
    with _LOCK:
        hit = _CAVITIES.get(key)
    if hit is not None:
        return hit

    o3d = import_open3d()
    lo, hi = model.bounds
    step = CAVITY_STEP_MM
    xs = np.arange(lo[0] + step / 2, hi[0], step)
    ys = np.arange(lo[1] + step / 2, hi[1], step)
    gx, gy = np.meshgrid(xs, ys)
    n = gx.size
    rays = np.zeros((n, 6), dtype=np.float32)
    rays[:, 0], rays[:, 1], rays[:, 2] = gx.ravel(), gy.ravel(), hi[2] + 10.0
    rays[:, 5] = -1.0
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(model.vertices.astype(np.float32)),
        o3d.core.Tensor(model.triangles.astype(np.uint32)),
    )
    t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    z = (hi[2] + 10.0 - t_hit).reshape(gx.shape)  # -inf where no hit
    rim_z = float(hi[2])
    low = np.isfinite(z) & (z < (lo[2] + rim_z) / 2 + 0.25 * (rim_z - lo[2]))
    if low.sum() < 4:
        raise ValueError(f"bin model {model.name or model.source}: no floor seen from above")
    floor_z = float(np.median(np.round(z[low])))  # the floor: the most common low height
    floor = np.isfinite(z) & (np.abs(z - floor_z) < 2.0)
    floor_z = float(np.median(z[floor]))
    erode = int(np.ceil(margin_mm / step))
    mask = floor.copy()
    for _ in range(erode):  # 4-neighbour erosion: the walls' foot left out
        m = mask.copy()
        m[1:, :] &= mask[:-1, :]
        m[:-1, :] &= mask[1:, :]
        m[:, 1:] &= mask[:, :-1]
        m[:, :-1] &= mask[:, 1:]
        mask = m
    if not mask.any():
        raise ValueError(f"bin model {model.name or model.source}: its floor region is empty")
    jj, ii = np.nonzero(mask)
    cav = Cavity(
        x_range=(float(xs[ii.min()] - step / 2), float(xs[ii.max()] + step / 2)),
        y_range=(float(ys[jj.min()] - step / 2), float(ys[jj.max()] + step / 2)),
        floor_z=floor_z,
        rim_z=rim_z,
        mask=mask,
        x0=float(xs[0]),
        y0=float(ys[0]),
        step=step,
    )
    with _LOCK:
        if len(_CAVITIES) > 64:
            _CAVITIES.clear()
        _CAVITIES[key] = cav
    return cav


@dataclass(frozen=True)
class FillLevel:
    """How full a bin is (see the module docstring).

    Attributes:
        level: the median over the floor region's cells of their tops above the inner
            floor (:func:`fill_from_points`), as a share of the inner depth (0 empty, 1 at
            the rim, > 1 above it); None when too few points lie over the floor region.
        empty, overfilled: the flags (None when ``level`` is).
        grid: rows x columns of levels (rows along the bin's y, columns along its x; None
            for a cell with too few points).
        points: how many measured points lay over the floor region.
        depth_mm: the inner depth (rim plane minus inner floor), mm.
        region: the floor region the grid covers, bin frame, mm: ``x`` and ``y`` ranges,
            ``floor_z`` and ``rim_z``.
        mean_level: the mean of the cells' tops as a share of the inner depth: the share
            of the cavity's volume under the contents' top surface (steadier than the
            median when items cover about half the floor, where the median jumps
            between the floor and their tops); None when ``level`` is.
    """

    level: float | None
    empty: bool | None
    overfilled: bool | None
    grid: list[list[float | None]]
    points: int
    depth_mm: float
    region: dict[str, Any] = field(default_factory=dict)
    mean_level: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "level": None if self.level is None else round(self.level, 4),
            "mean_level": None if self.mean_level is None else round(self.mean_level, 4),
            "empty": self.empty,
            "overfilled": self.overfilled,
            "grid": [[None if v is None else round(v, 4) for v in row] for row in self.grid],
            "points": self.points,
            "depth_mm": round(self.depth_mm, 2),
            "region_mm": self.region,
        }


def _percentile_sorted(
    values: np.ndarray, starts: np.ndarray, counts: np.ndarray, q: float
) -> np.ndarray:
    """The ``q``-th percentile of each group of ``values`` (K groups, each sorted, starting
    at ``starts`` with ``counts`` values): numpy's default (linear) percentile of every
    group at once, computed as numpy computes it."""
    if len(starts) == 0:
        return np.zeros(0)
    pos = (counts - 1) * (q / 100.0)
    below = np.floor(pos).astype(np.int64)
    above = np.minimum(below + 1, counts - 1)
    a, b = values[starts + below], values[starts + above]
    t = pos - below
    diff = b - a
    return np.where(t >= 0.5, b - diff * (1 - t), a + diff * t)  # numpy's _lerp


def fill_from_points(
    points_bin: np.ndarray,
    cavity: Cavity,
    grid: tuple[int, int] = DEFAULT_GRID,
    config: FillConfig = FillConfig(),
    hidden_xy: np.ndarray | None = None,
) -> FillLevel:
    """The fill of a bin from surface points in its own frame.

    The points over the floor region are binned into :attr:`FillConfig.cell_mm` cells
    seen straight down the bin's z axis; a cell's height is the top of what lies in it (the
    90th percentile of its points' heights, robust to noise). So a scanner that looks in
    at an angle, and sees the sides of the items and less of the floor behind them, still
    measures the top surface by area, as the truth does. Cells with no point (hidden or
    out of view) do not count.

    Args:
        points_bin: (N, 3) points (bin frame, mm): a scan's points moved by the inverse
            pose, or samples of a height map.
        cavity: the bin's floor region (:func:`cavity_of`).
        grid: (rows, columns) of the level grid, each 1..:data:`MAX_GRID`.
        config: the flags' thresholds.
        hidden_xy: (K, 2) bin-frame xy of floor points hidden from the scanner by the
            bin's contents (:func:`fill_level` finds them): a cell with no point of its
            own there counts at the floor's height (behind an item lies the floor, or a
            gap between items), so an oblique view of a few tall items does not read as
            a full bin.
    """
    rows, cols = check_grid(grid)
    p = np.asarray(points_bin, dtype=np.float64).reshape(-1, 3)
    depth = cavity.depth_mm
    ceiling = cavity.rim_z + max(1.5 * depth, 300.0)  # far above: not the bin's contents
    keep = cavity.contains(p[:, :2]) & (p[:, 2] > cavity.floor_z - 20.0) & (p[:, 2] < ceiling)
    p = p[keep]
    empty_grid: list[list[float | None]] = [[None] * cols for _ in range(rows)]
    region = {
        "x": [round(v, 1) for v in cavity.x_range],
        "y": [round(v, 1) for v in cavity.y_range],
        "floor_z": round(cavity.floor_z, 2),
        "rim_z": round(cavity.rim_z, 2),
    }
    (x0, x1), (y0, y1) = cavity.x_range, cavity.y_range
    cell = config.cell_mm
    nx, ny = max(1, int(np.ceil((x1 - x0) / cell))), max(1, int(np.ceil((y1 - y0) / cell)))
    ix = np.clip(((p[:, 0] - x0) / cell).astype(np.int64), 0, nx - 1)
    iy = np.clip(((p[:, 1] - y0) / cell).astype(np.int64), 0, ny - 1)
    key = iy * nx + ix
    h_all = np.maximum(p[:, 2] - cavity.floor_z, 0.0)
    order = np.lexsort((h_all, key))  # by cell, then by height within a cell
    key, h_all = key[order], h_all[order]
    cells, starts, counts = np.unique(key, return_index=True, return_counts=True)
    tops = _percentile_sorted(h_all, starts, counts, 90.0)
    if hidden_xy is not None and len(hidden_xy) and len(cells):
        hx = np.asarray(hidden_xy, dtype=np.float64).reshape(-1, 2)
        hkey = np.unique(
            np.clip(((hx[:, 1] - y0) / cell).astype(np.int64), 0, ny - 1) * nx
            + np.clip(((hx[:, 0] - x0) / cell).astype(np.int64), 0, nx - 1)
        )
        hkey = hkey[~np.isin(hkey, cells)]
        cells = np.concatenate([cells, hkey])
        tops = np.concatenate([tops, np.zeros(len(hkey))])
    if len(p) < config.min_points or len(cells) < config.min_cells:
        return FillLevel(None, None, None, empty_grid, len(p), depth, region)
    level = float(np.median(tops) / depth)
    empty = float(np.mean(tops > config.empty_mm)) < config.empty_share
    over = float(np.mean(tops > depth + config.overfill_mm)) > config.overfill_share
    cx = ((cells % nx) + 0.5) * cell / (x1 - x0)  # cell centres as shares of the region
    cy = ((cells // nx) + 0.5) * cell / (y1 - y0)
    ci = np.clip((cx * cols).astype(np.int64), 0, cols - 1)
    rj = np.clip((cy * rows).astype(np.int64), 0, rows - 1)
    levels = empty_grid
    for r in range(rows):
        for c in range(cols):
            sel = (rj == r) & (ci == c)
            if int(sel.sum()) >= config.grid_min_cells:
                levels[r][c] = float(np.median(tops[sel]) / depth)
    mean = float(np.mean(tops) / depth)
    return FillLevel(level, bool(empty), bool(over), levels, len(p), depth, region, mean)


def fill_level(
    xyz: np.ndarray,
    valid: np.ndarray,
    T_cam_bin: np.ndarray,
    model: BinModel,
    grid: tuple[int, int] = DEFAULT_GRID,
    config: FillConfig = FillConfig(),
) -> FillLevel:
    """The fill of the bin ``model`` posed at ``T_cam_bin`` in a scan.

    Args:
        xyz: (H, W, 3) the scan's points, camera frame, mm.
        valid: (H, W) bool, measured pixels.
        T_cam_bin: (4, 4) the bin's pose, bin -> camera, mm.
        model: the bin's mesh (bin frame, mm).
        grid, config: as in :func:`fill_from_points`.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    T = np.asarray(T_cam_bin, dtype=np.float64)
    points_bin = (xyz[valid] - T[:3, 3]) @ T[:3, :3]  # R^T (p - t), row-wise
    cavity = cavity_of(model, config.margin_mm)
    hidden = _hidden_by_contents(xyz, valid, T, cavity, config)
    return fill_from_points(points_bin, cavity, grid, config, hidden)


def _hidden_by_contents(
    xyz: np.ndarray, valid: np.ndarray, T: np.ndarray, cavity: Cavity, config: FillConfig
) -> np.ndarray | None:
    """(K, 2) bin-frame xy of the floor-region cells whose floor the scan cannot see
    because something over the floor region stands in front of it (the contents), found
    by projecting each cell's floor point into the scan (a pinhole fitted to it); None
    when the scan's grid is no pinhole's."""

    pin = fit_pinhole(xyz, valid)
    if pin is None:
        return None
    step = max(1, round(config.cell_mm / cavity.step))
    jj, ii = np.nonzero(cavity.mask[::step, ::step])
    fx = cavity.x0 + ii * step * cavity.step
    fy = cavity.y0 + jj * step * cavity.step
    floor = np.column_stack([fx, fy, np.full(len(fx), cavity.floor_z)])
    cam = floor @ T[:3, :3].T + T[:3, 3]
    H, W = valid.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(pin.fx * cam[:, 0] / cam[:, 2] + pin.cx).astype(np.int64)
        v = np.round(pin.fy * cam[:, 1] / cam[:, 2] + pin.cy).astype(np.int64)
    inside = (cam[:, 2] > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    idx = np.nonzero(inside)[0]
    seen = valid[v[idx], u[idx]]
    idx = idx[seen]
    measured = xyz[v[idx], u[idx]]
    in_front = measured[:, 2] < cam[idx, 2] - config.cell_mm  # something nearer than the floor
    m_bin = (measured - T[:3, 3]) @ T[:3, :3]
    over_region = cavity.contains(m_bin[:, :2]) & (m_bin[:, 2] > cavity.floor_z + config.empty_mm)
    hidden = idx[in_front & over_region]
    return floor[hidden, :2]


def check_grid(grid: tuple[int, int]) -> tuple[int, int]:
    """``grid`` as ``(rows, cols)``, each in 1..:data:`MAX_GRID`.

    Raises:
        ValueError: otherwise.
    """
    try:
        rows, cols = (int(v) for v in grid)
    except (TypeError, ValueError):
        raise ValueError(f"the fill grid must be rows x columns, got {grid!r}") from None
    if not (1 <= rows <= MAX_GRID and 1 <= cols <= MAX_GRID):
        raise ValueError(f"the fill grid must be 1..{MAX_GRID} x 1..{MAX_GRID}, got {rows}x{cols}")
    return rows, cols


def parse_grid(text: str) -> tuple[int, int]:
    """``"RxC"`` (e.g. ``3x3``) as ``(rows, cols)``; ValueError when malformed."""
    parts = str(text).lower().replace("×", "x").split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"the fill grid must be ROWSxCOLUMNS such as 3x3, got {text!r}")
    return check_grid((int(parts[0]), int(parts[1])))
