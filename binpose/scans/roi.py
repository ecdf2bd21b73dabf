"""A region of interest: the part of a scan where the bin is (``--roi``, ``?roi=``).

For cells with more than one bin or a cluttered view. Points outside the region are
ignored by the network's input and by the refinement: the scan's ``valid`` mask is
cleared there (and its points zeroed, as every invalid pixel is), before anything else
reads it.

Two forms (:func:`parse_roi`):

- an image rectangle ``x0,y0,x1,y1`` in pixels of the scan (columns ``x0 <= u < x1``,
  rows ``y0 <= v < y1``; four integers);
- a box ``x0,y0,z0,x1,y1,z1`` in the output frame (six numbers): the camera frame in mm,
  or with ``--extrinsic`` the robot base's frame in its ``--units``; a point is kept when
  it lies inside the axis-aligned box in that frame.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from binpose.errors import BinposeError, ScanFormatError
from binpose.frames import UNITS, OutputFrame
from binpose.jsontypes import JsonDict
from binpose.scans.types import Scan

__all__ = ["Roi", "parse_roi"]


@dataclass(frozen=True)
class Roi:
    """A region of interest (see the module docstring).

    Attributes:
        rect: ``(x0, y0, x1, y1)`` pixels, or None.
        box: ``(x0, y0, z0, x1, y1, z1)`` in ``frame``'s units, or None.
        frame: the frame ``box`` is given in (camera, mm, when no extrinsic is given).
    """

    rect: tuple[int, int, int, int] | None = None
    box: tuple[float, float, float, float, float, float] | None = None
    frame: OutputFrame = dataclasses.field(default_factory=OutputFrame)

    def __post_init__(self) -> None:
        if (self.rect is None) == (self.box is None):
            raise ValueError("a region of interest is either a rectangle or a box")

    def mask(self, scan: Scan) -> np.ndarray:
        """(H, W) bool: the scan's pixels inside the region.

        Raises:
            ScanFormatError: a rectangle that lies outside the scan's image.
        """
        h, w = scan.valid.shape
        if self.rect is not None:
            x0, y0, x1, y1 = self.rect
            if x0 >= w or y0 >= h:
                raise ScanFormatError(
                    scan.path,
                    f"the region of interest {self.describe()} lies outside its {w}x{h} image",
                )
            m = np.zeros((h, w), dtype=bool)
            m[y0:y1, x0:x1] = True
            return m
        assert self.box is not None
        T = self.frame.T_out_cam
        p = scan.xyz.reshape(-1, 3).astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        p *= UNITS[self.frame.units]
        lo, hi = np.array(self.box[:3]), np.array(self.box[3:])
        return np.all((p >= lo) & (p <= hi), axis=1).reshape(h, w)

    def apply(self, scan: Scan) -> Scan:
        """The scan with every pixel outside the region invalid (its point zeroed)."""
        keep = self.mask(scan) & scan.valid
        xyz = np.where(keep[..., None], scan.xyz, 0).astype(scan.xyz.dtype)
        return dataclasses.replace(scan, xyz=xyz, valid=keep)

    def describe(self) -> str:
        if self.rect is not None:
            return "pixels " + ",".join(str(v) for v in self.rect)
        assert self.box is not None
        return f"box {','.join(f'{v:g}' for v in self.box)} ({self.frame.name}, {self.frame.units})"

    def to_dict(self) -> JsonDict:
        if self.rect is not None:
            return {"rect_px": list(self.rect)}
        assert self.box is not None
        return {"box": list(self.box), "frame": self.frame.name, "units": self.frame.units}


def parse_roi(text: str, frame: OutputFrame | None = None) -> Roi:
    """``--roi`` / ``?roi=``: four integers (an image rectangle, pixels) or six numbers (a
    box in ``frame``; camera, mm when None).

    Raises:
        BinposeError: malformed text or an empty region (the message says which).
    """
    parts = [p.strip() for p in str(text).split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise BinposeError(
            f"--roi {text!r}: give x0,y0,x1,y1 (pixels) or x0,y0,z0,x1,y1,z1 (a box in the "
            "output frame)"
        ) from None
    if not all(np.isfinite(values)):
        raise BinposeError(f"--roi {text!r}: every value must be finite")
    if len(values) == 4:
        if not all(v == int(v) and v >= 0 for v in values):
            raise BinposeError(f"--roi {text!r}: pixel coordinates are integers >= 0")
        x0, y0, x1, y1 = (int(v) for v in values)
        if x1 <= x0 or y1 <= y0:
            raise BinposeError(f"--roi {text!r}: the rectangle is empty (x1 <= x0 or y1 <= y0)")
        return Roi(rect=(x0, y0, x1, y1))
    if len(values) == 6:
        lo, hi = values[:3], values[3:]
        if any(b <= a for a, b in zip(lo, hi, strict=True)):
            raise BinposeError(f"--roi {text!r}: the box is empty (each max must exceed its min)")
        box = (values[0], values[1], values[2], values[3], values[4], values[5])
        return Roi(box=box, frame=frame or OutputFrame())
    raise BinposeError(
        f"--roi {text!r}: {len(values)} numbers; give 4 (x0,y0,x1,y1 pixels) or 6 "
        "(x0,y0,z0,x1,y1,z1, a box in the output frame)"
    )
