"""Bin shapes for the simulator: the dataset's classes jittered, and sizes beyond them.

The shapes themselves (:class:`BinSpec`, :data:`BIN_CLASSES`, :func:`make_bin_mesh`) live
in :mod:`binpose.bins.shapes`, where the bin catalogue builds the same meshes; they are
re-exported here.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from binpose.bins.shapes import BIN_CLASSES, BinSpec, bin_corners, make_bin_mesh, write_bin_stl
from binpose.errors import BinposeError

__all__ = [
    "BIN_CLASSES",
    "RANDOM_SIZE_CLASS",
    "BinSpec",
    "bin_corners",
    "make_bin_mesh",
    "sample_bin_spec",
    "sample_random_bin_spec",
    "write_bin_stl",
]


def sample_bin_spec(
    rng: np.random.Generator,
    name: str | None = None,
    jitter: float = 0.1,
) -> BinSpec:
    """A bin of a size class with its sizes jittered, for variety near the real classes.

    Args:
        rng: the random generator (deterministic for a seed).
        name: a key of :data:`BIN_CLASSES`; None picks one at random.
        jitter: relative size change, each extent scaled by a factor in
            ``[1 - jitter, 1 + jitter]`` (x, y and z independently); 0 keeps the class.

    Returns:
        A :class:`BinSpec`, extents rounded to 1 mm.
    """
    if name is None:
        name = sorted(BIN_CLASSES)[int(rng.integers(len(BIN_CLASSES)))]
    if name not in BIN_CLASSES:
        raise BinposeError(f"unknown bin class {name!r}; known: {', '.join(BIN_CLASSES)}")
    if not 0.0 <= jitter < 0.5:
        raise ValueError(f"jitter must be in [0, 0.5), got {jitter}")
    base = BIN_CLASSES[name]
    if jitter == 0:
        return base
    sx, sy, sz = rng.uniform(1.0 - jitter, 1.0 + jitter, size=3)
    wall = float(np.clip(base.wall + rng.uniform(-3, 3), 6, 20))
    return dataclasses.replace(
        base,
        x_min=float(np.round(base.x_min * sx)),
        x_max=float(np.round(base.x_max * sx)),
        y_half=float(np.round(base.y_half * sy)),
        z_min=float(np.round(base.z_min * sz)),
        z_max=float(np.round(base.z_max * sz)),
        wall=round(wall, 1),
        floor=round(float(np.clip(base.floor + rng.uniform(-3, 3), 6, 20)), 1),
        albedo=float(np.clip(base.albedo + rng.uniform(-0.08, 0.08), 0.05, 0.95)),
    )


RANDOM_SIZE_CLASS = "random"
"""The name of a bin whose size is drawn outside the table (:func:`sample_random_bin_spec`)."""


def sample_random_bin_spec(
    rng: np.random.Generator,
    length_mm: tuple[float, float] = (300.0, 760.0),
    draft_deg: tuple[float, float] = (0.0, 0.0),
) -> BinSpec:
    """A bin whose size is drawn beyond the dataset's six classes.

    Outer length uniform in ``length_mm``, width 0.5..0.9 of it, height 100..330 mm
    (at most 0.8 of the width), the origin 35..65 % of the height above the bottom (as the
    classes' frames vary), walls and floor 8..18 mm, a rim or flange 0..30 mm wide in 70 %
    of the bins, handle cut-outs in half, albedo 0.1..0.9, draft uniform in ``draft_deg``.

    Returns:
        A :class:`BinSpec` named :data:`RANDOM_SIZE_CLASS`, extents rounded to 1 mm.
    """
    for _ in range(100):  # a draw whose handle, rim or draft leave no wall is drawn again
        try:
            return _random_bin_spec(rng, length_mm, draft_deg)
        except ValueError:
            continue
    raise BinposeError(f"no usable random bin within length {length_mm} after 100 draws")


def _random_bin_spec(
    rng: np.random.Generator, length_mm: tuple[float, float], draft_deg: tuple[float, float]
) -> BinSpec:
    """One draw of :func:`sample_random_bin_spec` (ValueError when it leaves no cavity)."""
    length = float(rng.uniform(*length_mm))
    width = length * float(rng.uniform(0.5, 0.9))
    height = min(float(rng.uniform(100.0, 330.0)), 0.8 * width)
    below = height * float(rng.uniform(0.35, 0.65))
    wall = round(float(rng.uniform(8.0, 18.0)), 1)
    floor = round(float(rng.uniform(8.0, 18.0)), 1)
    rim_w, rim_h = 0.0, 0.0
    if rng.random() < 0.7:
        rim_w, rim_h = (
            round(float(rng.uniform(4.0, 30.0)), 1),
            round(float(rng.uniform(10.0, 25.0)), 1),
        )
    handle_w = handle_h = 0.0
    if rng.random() < 0.5:
        handle_w = round(float(rng.uniform(0.2, 0.45)) * width, 1)
        handle_h = round(float(rng.uniform(20.0, 40.0)), 1)
        if handle_h >= height - floor - rim_h - 40.0:
            handle_w = handle_h = 0.0
    return BinSpec(
        RANDOM_SIZE_CLASS,
        x_min=-float(np.round(length / 2)),
        x_max=float(np.round(length / 2)),
        y_half=float(np.round(width / 2)),
        z_min=-float(np.round(below)),
        z_max=float(np.round(height - below)),
        wall=wall,
        floor=floor,
        rim_width=rim_w,
        rim_height=rim_h,
        handle_width=handle_w,
        handle_height=handle_h,
        albedo=round(float(rng.uniform(0.1, 0.9)), 3),
        draft_deg=round(float(rng.uniform(*draft_deg)), 2),
    )
