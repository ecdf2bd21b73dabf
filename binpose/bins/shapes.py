"""Bin shapes: open boxes with real walls, in the bin frame of the bin dataset.

Bin frame (as in the reference data): x along the long side, y along the short side, z out
of the opening (the cavity opens towards +z), origin on the bin's symmetry axis; mm. The
outer axis-aligned bounding box of a model is exactly the ``x``, ``y``, ``z`` ranges of its
:class:`BinSpec` (the annotation corners of a real-like scan are its 8 corners).

A bin is built from non-overlapping boxes: a floor slab, two long walls, two short walls,
optionally a rim band at the top (the walls below it set back by ``rim_width``, so the rim
sticks out) and handle cut-outs in the short walls (the wall around the hole is split into
four boxes). Faces between touching boxes lie inside the solid, where no ray reaches.

The scanner simulator draws these shapes (``data_tools.simulator``); the bin catalogue
(:mod:`binpose.bins.catalogue`) builds its built-in bins and ``bins add --size`` bins from
them, so a bin named at prediction time is the very mesh the simulator rendered.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from binpose._deps import import_open3d
from binpose.bins.mesh import TriMesh, box_mesh
from binpose.errors import BinposeError
from binpose.io_utils import atomic_path

__all__ = [
    "BIN_CLASSES",
    "BinSpec",
    "bin_corners",
    "make_bin_mesh",
    "open_box_spec",
    "write_bin_stl",
]


@dataclass(frozen=True)
class BinSpec:
    """The shape of one bin, mm, in the bin frame.

    Attributes:
        name: the size class (a key of :data:`BIN_CLASSES`).
        x_min, x_max: outer extent along the long side.
        y_half: outer half extent along the short side (the model is symmetric in y).
        z_min, z_max: bottom of the floor and top of the rim (the opening).
        wall: wall thickness (the inner rim lies this far inside the outer one).
        floor: floor thickness.
        rim_width: how far the rim band sticks out beyond the walls below it (0: no rim).
        rim_height: height of the rim band (ignored when ``rim_width`` is 0).
        handle_width: width (along y) of the handle cut-outs in the short walls (0: none).
        handle_height: height of the cut-outs.
        albedo: diffuse reflectance in [0, 1] used by the scanner's intensity model.
        draft_deg: the walls' draft angle (0..10 deg): the outside tapers inwards towards
            the bottom by ``tan(draft)`` mm per mm of height, as moulded bins do; the
            opening keeps the outer extents (0: straight walls).
    """

    name: str
    x_min: float
    x_max: float
    y_half: float
    z_min: float
    z_max: float
    wall: float = 15.0
    floor: float = 15.0
    rim_width: float = 0.0
    rim_height: float = 0.0
    handle_width: float = 0.0
    handle_height: float = 0.0
    albedo: float = 0.5
    draft_deg: float = 0.0

    def __post_init__(self) -> None:
        if not (self.x_max > self.x_min and self.y_half > 0 and self.z_max > self.z_min):
            raise ValueError(f"bin {self.name!r}: empty extents {self}")
        inner_y = self.y_half - self.rim_width - self.wall
        inner_x = (self.x_max - self.x_min) / 2 - self.rim_width - self.wall
        wall_h = self.z_max - self.z_min - self.floor - self.rim_height
        if min(self.wall, self.floor) <= 0 or inner_x <= 0 or inner_y <= 0 or wall_h <= 0:
            raise ValueError(f"bin {self.name!r}: walls, floor and rim leave no cavity: {self}")
        if self.handle_width > 0 and (
            self.handle_width >= 2 * inner_y - 20 or self.handle_height >= wall_h - 20
        ):
            raise ValueError(f"bin {self.name!r}: handle cut-out larger than its wall: {self}")
        if not 0.0 <= self.albedo <= 1.0:
            raise ValueError(f"bin {self.name!r}: albedo must be in [0, 1], got {self.albedo}")
        if not 0.0 <= self.draft_deg <= 10.0:
            raise ValueError(
                f"bin {self.name!r}: draft must be in [0, 10] deg, got {self.draft_deg}"
            )
        if self.taper_mm >= inner_y:
            raise ValueError(f"bin {self.name!r}: the draft closes the cavity: {self}")

    @property
    def taper_mm(self) -> float:
        """How much narrower (per side) the bin is at its bottom than at its opening, mm."""
        return float((self.z_max - self.z_min) * np.tan(np.radians(self.draft_deg)))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(min, max)``, each (3,) mm: the outer bounding box in the bin frame."""
        return (
            np.array([self.x_min, -self.y_half, self.z_min]),
            np.array([self.x_max, self.y_half, self.z_max]),
        )


# The size classes of the reference data (outer box, mm); walls about 15 mm. Rims, handles
# and albedos are plausible choices for each kind of bin, not measured values.
BIN_CLASSES: dict[str, BinSpec] = {
    s.name: s
    for s in (
        BinSpec("grey_box", -300, 300, 200, -42, 68, rim_width=8, rim_height=18,
                handle_width=120, handle_height=30, albedo=0.35),
        BinSpec("small_white_basket", -192, 192, 143, -75, 95, wall=12, rim_width=6,
                rim_height=15, handle_width=90, handle_height=35, albedo=0.85),
        BinSpec("large_wooden_box", -355, 355, 175, -130, 160, wall=18, floor=18, albedo=0.55),
        BinSpec("golden_bin", -234, 236, 182, -93, 77, rim_width=10, rim_height=20,
                albedo=0.65),
        BinSpec("small_grey_basket", -175, 175, 130, -101, 119, wall=12, rim_width=6,
                rim_height=15, handle_width=80, handle_height=35, albedo=0.3),
        BinSpec("carton", -236, 236, 208, -52, 48, wall=8, floor=8, albedo=0.6),
    )
}  # fmt: skip


LIP_HEIGHT_MM = 15.0
"""Height of the rim band of an :func:`open_box_spec` bin with a lip."""


def open_box_spec(
    name: str,
    length_mm: float,
    width_mm: float,
    height_mm: float,
    wall_mm: float = 15.0,
    floor_mm: float = 15.0,
    draft_deg: float = 0.0,
    lip_mm: float = 0.0,
) -> BinSpec:
    """An open box of outer ``length x width x height`` mm, its frame's origin at the
    centre of the outer box (z out of the opening, x along the long side).

    Args:
        name: the bin's name.
        length_mm, width_mm, height_mm: outer extents (length >= width), mm.
        wall_mm, floor_mm: wall and floor thickness, mm.
        draft_deg: the walls' draft (0..10 deg; the opening keeps the outer extents).
        lip_mm: a rim band this wide round the opening, :data:`LIP_HEIGHT_MM` high (0: none).

    Raises:
        ValueError: the sizes leave no cavity or length < width (the message says which).
    """
    if not length_mm >= width_mm > 0 or not height_mm > 0:
        raise ValueError(
            f"a bin's outer size needs length >= width > 0 and height > 0 (x runs along "
            f"the long side), got {length_mm:g} x {width_mm:g} x {height_mm:g} mm"
        )
    lip = float(lip_mm)
    return BinSpec(
        name,
        x_min=-length_mm / 2,
        x_max=length_mm / 2,
        y_half=width_mm / 2,
        z_min=-height_mm / 2,
        z_max=height_mm / 2,
        wall=float(wall_mm),
        floor=float(floor_mm),
        rim_width=lip,
        rim_height=min(LIP_HEIGHT_MM, height_mm / 4) if lip > 0 else 0.0,
        draft_deg=float(draft_deg),
    )


def _wall_with_hole(
    lo: np.ndarray, hi: np.ndarray, hole_y: float, hole_z: tuple[float, float]
) -> list[TriMesh]:
    """A short wall (box lo..hi) with a centred rectangular hole |y| < hole_y, z in hole_z."""
    z0, z1 = hole_z
    (x0, y0, zb), (x1, y1, zt) = lo, hi
    return [
        box_mesh((x0, y0, zb), (x1, y1, z0)),  # below the hole
        box_mesh((x0, y0, z1), (x1, y1, zt)),  # above the hole
        box_mesh((x0, y0, z0), (x1, -hole_y, z1)),  # beside it
        box_mesh((x0, hole_y, z0), (x1, y1, z1)),
    ]


def make_bin_mesh(spec: BinSpec) -> TriMesh:
    """The bin as a closed triangle mesh in the bin frame (mm).

    Args:
        spec: the bin's shape.

    Returns:
        A :class:`TriMesh` whose bounding box is ``spec.bounds``.
    """
    r = spec.rim_width if spec.rim_width > 0 else 0.0
    rim_h = spec.rim_height if r > 0 else 0.0
    w, f = spec.wall, spec.floor
    X0, X1, Y, Z0, Z1 = spec.x_min, spec.x_max, spec.y_half, spec.z_min, spec.z_max
    xo0, xo1, yo = X0 + r, X1 - r, Y - r  # outer faces of the walls below the rim
    xi0, xi1, yi = xo0 + w, xo1 - w, yo - w  # inner faces (the cavity)
    zf, zw = Z0 + f, Z1 - rim_h  # top of the floor, top of the plain walls

    parts = [
        box_mesh((xo0, -yo, Z0), (xo1, yo, zf)),  # floor
        box_mesh((xo0, yi, zf), (xo1, yo, zw)),  # long walls (+y, -y)
        box_mesh((xo0, -yo, zf), (xo1, -yi, zw)),
    ]
    for x_lo, x_hi in ((xi1, xo1), (xo0, xi0)):  # short walls (+x, -x)
        lo, hi = np.array([x_lo, -yi, zf]), np.array([x_hi, yi, zw])
        if spec.handle_width > 0:
            top = zw - 12.0
            parts += _wall_with_hole(lo, hi, spec.handle_width / 2, (top - spec.handle_height, top))
        else:
            parts.append(box_mesh(lo, hi))
    if rim_h > 0:
        parts += [
            box_mesh((X0, yi, zw), (X1, Y, Z1)),
            box_mesh((X0, -Y, zw), (X1, -yi, Z1)),
            box_mesh((xi1, -yi, zw), (X1, yi, Z1)),
            box_mesh((X0, -yi, zw), (xi0, yi, Z1)),
        ]
    mesh = TriMesh.merge(parts)
    if spec.draft_deg > 0:
        mesh = _taper(mesh, spec)
    return mesh


def _taper(mesh: TriMesh, spec: BinSpec) -> TriMesh:
    """The walls drafted: x and y scaled about the bin's axis by a factor that falls
    linearly from 1 at the opening to ``1 - taper / half extent`` at the bottom.

    The map is linear along every axis-aligned edge and keeps each axis-aligned plane a
    plane, so the boxes' faces stay flat and touching faces keep touching.
    """
    xc = (spec.x_min + spec.x_max) / 2
    hx, hy = (spec.x_max - spec.x_min) / 2, spec.y_half
    depth = (spec.z_max - mesh.vertices[:, 2]) / (spec.z_max - spec.z_min)  # 0 top, 1 bottom
    v = mesh.vertices.copy()
    v[:, 0] = xc + (v[:, 0] - xc) * (1.0 - depth * spec.taper_mm / hx)
    v[:, 1] = v[:, 1] * (1.0 - depth * spec.taper_mm / hy)
    return TriMesh(v, mesh.triangles)


def bin_corners(spec: BinSpec) -> np.ndarray:
    """(8, 3) float64 corners of the bin's outer bounding box in the bin frame, mm.

    Order: x varies slowest, then y, then z (``itertools.product`` of min/max).
    """
    lo, hi = spec.bounds
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )


def write_bin_stl(mesh: TriMesh, path: str | Path) -> Path:
    """Write ``mesh`` as a binary STL (mm) atomically with open3d; returns the path."""

    o3d = import_open3d()
    path = Path(path)
    with atomic_path(path) as tmp:
        ok = o3d.io.write_triangle_mesh(str(tmp), mesh.to_open3d(), write_ascii=False)
        if not ok:
            raise BinposeError(f"{path}: open3d could not write the STL")
    return path
