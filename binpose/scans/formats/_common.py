"""What the point-cloud readers share: sizes, the format of a file's first bytes, the
points of a cloud and their pixel grid, header lines."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from binpose._deps import import_cv2
from binpose.errors import ScanFormatError
from binpose.scans.arrays import NPY_MAGIC, NPZ_MAGICS
from binpose.scans.exr import EXR_MAGIC
from binpose.scans.images import intensity_to_unit

__all__ = [
    "ANNOTATION_RE",
    "HEADER_LIMIT",
    "POSITIONS_RE",
    "Cloud",
    "MissingSizeError",
    "Size",
    "check_size_arg",
    "grid_size",
    "header_lines",
    "native_order",
    "parse_size",
    "rgb_to_unit_gray",
    "scan_kind",
]

ANNOTATION_RE = re.compile(r"^(scan_\d+)\.txt$")
POSITIONS_RE = re.compile(r"^(scan_\d+)_positions\.exr$")
HEADER_LIMIT = 1 << 20  # a PCD/PLY header longer than 1 MiB is not a header

Size = tuple[int, int]


class MissingSizeError(ScanFormatError):
    """An unorganised point cloud (a PLY without width and height, a PCD with ``HEIGHT 1``)
    read without a ``size``: the pixel grid cannot be known.

    Attributes:
        points: the number of points in the file.
    """

    def __init__(self, path: str | Path | None, points: int, hint: str) -> None:
        self.points = points
        super().__init__(
            path,
            f"an unorganised point cloud of {points} points: the file gives no width x "
            f"height ({hint}), so the size W x H must be given",
        )


def parse_size(text: str) -> Size:
    """``"2064x1544"`` -> ``(2064, 1544)``: (width, height) in pixels.

    Raises:
        ValueError: not two positive integers separated by ``x`` (or ``X``, ``*``, ``,``).
    """
    m = re.fullmatch(r"\s*(\d+)\s*[xX*,]\s*(\d+)\s*", text)
    if m is None or int(m.group(1)) <= 0 or int(m.group(2)) <= 0:
        raise ValueError(f"size must be WIDTHxHEIGHT in pixels, e.g. 2064x1544; got {text!r}")
    return int(m.group(1)), int(m.group(2))


def check_size_arg(size: Size | None) -> Size | None:
    """A reader's ``size`` argument as ``(width, height)`` ints, or None.

    Raises:
        ValueError: not two positive ints.
    """
    if size is None:
        return None
    try:
        w, h = size
    except (TypeError, ValueError):
        raise ValueError(f"size must be (width, height), got {size!r}") from None
    if any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0 for v in (w, h)):
        raise ValueError(f"size must be two positive ints (width, height), got {size!r}")
    return int(w), int(h)


def scan_kind(data: bytes) -> str | None:
    """The scan format of a file from its first bytes.

    Returns:
        ``"exr"``, ``"npy"``, ``"npz"``, ``"ply"`` (starts with the line ``ply``) or
        ``"pcd"`` (its first line that is not a ``#`` comment starts with ``VERSION`` or
        ``FIELDS``); None for anything else.
    """
    if data.startswith(EXR_MAGIC):
        return "exr"
    if data.startswith(NPY_MAGIC):
        return "npy"
    if data.startswith(NPZ_MAGICS):
        return "npz"
    if data.startswith((b"ply\n", b"ply\r\n")):
        return "ply"
    for line in data[:4096].split(b"\n"):
        line = line.strip()
        if line and not line.startswith(b"#"):
            return "pcd" if line.split()[0].upper() in (b"VERSION", b"FIELDS") else None
    return None


# -- intensity ------------------------------------------------------------------------------
def rgb_to_unit_gray(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) R, G, B -> (H, W) float32 gray in [0, 1] (OpenCV's weights for 8/16 bit)."""
    if rgb.dtype in (np.uint8, np.uint16):
        cv2 = import_cv2()
        return intensity_to_unit(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY))
    weights = np.array([0.299, 0.587, 0.114], np.float32)
    return intensity_to_unit(np.nan_to_num(rgb.astype(np.float32)) @ weights)


@dataclass(frozen=True)
class Cloud:
    """Points of a file in its order: xyz (N, 3) camera frame mm; intensity (N,) or None;
    rgb (N, 3) or None; both as stored."""

    xyz: np.ndarray
    intensity: np.ndarray | None = None
    rgb: np.ndarray | None = None

    def to_image(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Row-major (H, W, 3) float32 points (mm) and (H, W) float32 [0, 1] or None."""
        xyz = self.xyz.astype(np.float32, copy=False).reshape(height, width, 3)
        if self.intensity is not None:
            return xyz, intensity_to_unit(self.intensity.reshape(height, width))
        if self.rgb is not None:
            return xyz, rgb_to_unit_gray(self.rgb.reshape(height, width, 3))
        return xyz, None


def grid_size(
    name: str | Path,
    n_points: int,
    in_file: Size | None,
    source: str,
    size: Size | None,
    how_to_say: str,
) -> Size:
    """The (width, height) of a cloud of ``n_points`` from the file and/or ``size``."""
    if in_file is not None and size is not None and in_file != size:
        raise ScanFormatError(
            name,
            f"the file is {in_file[0]}x{in_file[1]} ({source}) but the given size is "
            f"{size[0]}x{size[1]}",
        )
    wh = in_file or size
    if wh is None:
        raise MissingSizeError(name, n_points, how_to_say)
    w, h = wh
    if w * h != n_points:
        where = source if in_file is not None else "the given size"
        raise ScanFormatError(
            name, f"{n_points} points, but {w}x{h} ({where}) is {w * h} pixels; they must match"
        )
    return wh


def native_order(values: np.ndarray) -> np.ndarray:
    """A column of a binary file in the machine's byte order (big-endian PLYs)."""
    return values.astype(values.dtype.newbyteorder("="), copy=False)


def header_lines(data: bytes, name: str | Path, last: bytes, what: str) -> tuple[list[str], int]:
    """The header's lines up to and including the one starting with ``last``, and the
    offset just after it."""
    lines, pos = [], 0
    while pos < min(len(data), HEADER_LIMIT):
        end = data.find(b"\n", pos)
        if end < 0:
            break
        line = data[pos:end].rstrip(b"\r")
        pos = end + 1
        try:
            text = line.decode("ascii").strip()
        except UnicodeDecodeError:
            raise ScanFormatError(name, f"{what} header holds non-ASCII bytes") from None
        lines.append(text)
        if text.split(maxsplit=1)[:1] == [last.decode()]:
            return lines, pos
    raise ScanFormatError(
        name, f"truncated or not a {what} file: no '{last.decode()}' line ending the header"
    )
