"""Bounds of a bin's mesh ``bin.stl`` (mm, bin frame), for checking annotated corners.

A tiny reader (binary and ASCII STL) rather than open3d: ``data check`` only needs the
axis-aligned bounds, loading open3d costs about a second, and open3d returns an empty
mesh on a corrupt file where this reader says what is wrong.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from binpose.errors import ScanFormatError

__all__ = ["box_corners", "read_stl_bounds", "read_stl_vertices"]

_FLOAT = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_VERTEX_RE = re.compile(rf"vertex\s+({_FLOAT})\s+({_FLOAT})\s+({_FLOAT})")


def read_stl_vertices(path: str | Path) -> np.ndarray:
    """All triangle vertices of an STL file.

    Returns:
        (3 * n_triangles, 3) float64, in the file's units (mm for ``bin.stl``).

    Raises:
        ScanFormatError: unreadable, truncated or empty.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScanFormatError(path, f"cannot read STL ({exc.strerror})") from None
    if len(raw) >= 84:
        n = int(np.frombuffer(raw, dtype="<u4", count=1, offset=80)[0])
        if len(raw) == 84 + 50 * n and n > 0:
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
            tris = np.frombuffer(raw, dtype=rec, count=n, offset=84)
            return tris["v"].reshape(-1, 3).astype(np.float64)
    head = raw[:256].lstrip().lower()
    if head.startswith(b"solid"):
        text = raw.decode("ascii", errors="replace")
        verts = np.array(_VERTEX_RE.findall(text), dtype=np.float64).reshape(-1, 3)
        if len(verts) >= 3:
            return verts
    raise ScanFormatError(path, "not a readable STL mesh (truncated, empty or corrupt)")


def read_stl_bounds(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds ``(lo, hi)``, each (3,) float64 mm, of an STL mesh."""
    v = read_stl_vertices(path)
    if not np.isfinite(v).all():
        raise ScanFormatError(path, "STL holds non-finite coordinates")
    return v.min(axis=0), v.max(axis=0)


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 8 corners of the box ``[lo, hi]``: (8, 3), bit k of the row index picks axis k."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    idx = np.arange(8)
    bits = np.stack([(idx >> k) & 1 for k in range(3)], axis=1).astype(bool)
    return np.where(bits, hi, lo)
