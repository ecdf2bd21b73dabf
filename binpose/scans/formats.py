"""Read any scan file a scanner SDK writes: one reader for the CLI and the service.

A scan is an organised point cloud: per pixel of the camera, the measured point in the
**camera frame, in millimetres**. Accepted files (:func:`read_any_scan` on disk,
:func:`decode_any_scan` for uploaded bytes):

- the dataset's annotation ``scan_NNN.txt`` or positions ``scan_NNN_positions.exr``:
  :func:`binpose.scans.read_scan` (intensity PNG and annotation beside it);
- any other EXR: the dataset's layout (three float channels, X in B, Y in G, Z in R, as
  OpenCV reads and writes them) or channels named X, Y, Z (through OpenEXR;
  :mod:`binpose.scans.exr`). The intensity is read from a
  PNG beside it only when named after it (:func:`intensity_beside`); no annotation;
- ``.npy`` / ``.npz``: (H, W, 3) XYZ or (H, W, 4) XYZ + intensity in [0, 1], or an
  ``.npz`` with ``xyz`` + ``intensity`` (:mod:`binpose.scans.arrays`);
- ``.pcd`` (PCL): ASCII, binary or binary_compressed, organised as ``WIDTH`` x ``HEIGHT``
  (``HEIGHT`` > 1), NaN for points without a measurement (:func:`read_pcd`);
- ``.ply`` as PhoXi Control writes it: one vertex per pixel in row-major order, (0, 0, 0)
  for pixels without a measurement, the size from the file or from ``size``
  (:func:`read_ply`).

A file whose name ends otherwise is recognised by its first bytes (:func:`scan_kind`).
Whatever the format, validity is that of the dataset's EXRs
(:func:`binpose.scans.validity.sanitize_positions`): non-finite points, points at z <= 0 and
points outside the working range are dropped and counted in ``Scan.dropped`` (a PCD's
all-NaN points are PCL's "no measurement": unmeasured, like the dataset's (0, 0, 0), not
counted).

**Intensity** of a point cloud, scaled to [0, 1] (``intensity_to_unit``): a PCD field or PLY
property ``intensity``; else the gray of ``rgb`` (PCD) or ``red``/``green``/``blue`` (PLY),
with OpenCV's RGB -> gray weights, as the dataset's ``colors.png``; else PhoXi's
``Texture32`` (PLY). uint8 values are divided by 255, uint16 by 65535; other values are
taken as floats: non-finite and negative ones become 0, and when the largest exceeds 1 all
are divided by it (PhoXi's texture has no fixed range).

Every bad input is a one-line :class:`~binpose.errors.ScanFormatError` naming the file.
"""

from __future__ import annotations

import dataclasses
import io
import os
import re
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from binpose._deps import import_cv2, import_open3d
from binpose.errors import ScanFormatError
from binpose.scans.arrays import NPY_MAGIC, NPZ_MAGICS, SizeCheck, decode_scan_array
from binpose.scans.exr import EXR_MAGIC, decode_positions_exr_raw, read_positions_exr
from binpose.scans.images import intensity_to_unit, read_intensity_png
from binpose.scans.reader import read_scan, scan_from_arrays
from binpose.scans.types import Scan

__all__ = [
    "SCAN_SUFFIXES",
    "MissingSizeError",
    "collect_scan_paths",
    "decode_any_scan",
    "intensity_beside",
    "intensity_to_unit",
    "parse_size",
    "read_any_scan",
    "read_pcd",
    "read_ply",
    "scan_kind",
]

SCAN_SUFFIXES = (".txt", ".exr", ".npy", ".npz", ".pcd", ".ply")
"""The file name endings of scans (any case); others are recognised by their content."""

_KIND_OF_SUFFIX = {".exr": "exr", ".npy": "npy", ".npz": "npz", ".pcd": "pcd", ".ply": "ply"}
_ANNOTATION_RE = re.compile(r"^(scan_\d+)\.txt$")
_POSITIONS_RE = re.compile(r"^(scan_\d+)_positions\.exr$")
_HEADER_LIMIT = 1 << 20  # a PCD/PLY header longer than 1 MiB is not a header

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


def _check_size_arg(size: Size | None) -> Size | None:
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
def _rgb_to_unit_gray(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) R, G, B -> (H, W) float32 gray in [0, 1] (OpenCV's weights for 8/16 bit)."""
    if rgb.dtype in (np.uint8, np.uint16):
        cv2 = import_cv2()
        return intensity_to_unit(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY))
    weights = np.array([0.299, 0.587, 0.114], np.float32)
    return intensity_to_unit(np.nan_to_num(rgb.astype(np.float32)) @ weights)


@dataclass(frozen=True)
class _Cloud:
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
            return xyz, _rgb_to_unit_gray(self.rgb.reshape(height, width, 3))
        return xyz, None


def _grid(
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


def _native(values: np.ndarray) -> np.ndarray:
    """A column of a binary file in the machine's byte order (big-endian PLYs)."""
    return values.astype(values.dtype.newbyteorder("="), copy=False)


# -- PCD ------------------------------------------------------------------------------------
_PCD_TYPES = {
    ("F", 4): "<f4",
    ("F", 8): "<f8",
    ("I", 1): "i1",
    ("I", 2): "<i2",
    ("I", 4): "<i4",
    ("I", 8): "<i8",
    ("U", 1): "u1",
    ("U", 2): "<u2",
    ("U", 4): "<u4",
    ("U", 8): "<u8",
}
_PCD_SIZE_HINT = "a PCD is organised when HEIGHT > 1"


@dataclass(frozen=True)
class _PcdHeader:
    fields: list[str]
    dtypes: list[np.dtype]
    counts: list[int]
    width: int
    height: int
    points: int
    encoding: str
    offset: int  # where the data begins

    @property
    def row_dtype(self) -> np.dtype:
        return np.dtype(
            [(f"f{i}", d, (c,)) if c > 1 else (f"f{i}", d) for i, (d, c) in
             enumerate(zip(self.dtypes, self.counts, strict=True))]
        )  # fmt: skip

    def column(self, field: str) -> int | None:
        """Index of the first field of that name (any case) with COUNT 1, or None."""
        for i, (f, c) in enumerate(zip(self.fields, self.counts, strict=True)):
            if f.lower() == field and c == 1:
                return i
        return None


def _header_lines(data: bytes, name: str | Path, last: bytes, what: str) -> tuple[list[str], int]:
    """The header's lines up to and including the one starting with ``last``, and the
    offset just after it."""
    lines, pos = [], 0
    while pos < min(len(data), _HEADER_LIMIT):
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


def _pcd_header(data: bytes, name: str | Path) -> _PcdHeader:
    if scan_kind(data) != "pcd":
        raise ScanFormatError(
            name, "not a PCD file (its header does not begin with VERSION or FIELDS)"
        )
    lines, offset = _header_lines(data, name, b"DATA", "PCD")
    entries: dict[str, list[str]] = {}
    for line in lines:
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        entries[key.upper()] = values

    def ints(key: str, default: list[int] | None = None) -> list[int]:
        if key not in entries:
            if default is None:
                raise ScanFormatError(name, f"PCD header has no {key} line")
            return default
        try:
            return [int(v) for v in entries[key]]
        except ValueError:
            raise ScanFormatError(
                name, f"PCD header: {key} must be integers, got {' '.join(entries[key])!r}"
            ) from None

    if "FIELDS" not in entries or "TYPE" not in entries:
        raise ScanFormatError(name, "not a PCD file: no FIELDS and TYPE lines in the header")
    fields = entries["FIELDS"]
    sizes, types = ints("SIZE"), [t.upper() for t in entries["TYPE"]]
    counts = ints("COUNT", [1] * len(fields))
    if not (len(fields) == len(sizes) == len(types) == len(counts)) or not fields:
        raise ScanFormatError(
            name,
            f"PCD header: FIELDS, SIZE, TYPE and COUNT differ in length ({len(fields)}, "
            f"{len(sizes)}, {len(types)}, {len(counts)})",
        )
    dtypes = []
    for f, t, s, c in zip(fields, types, sizes, counts, strict=True):
        if (t, s) not in _PCD_TYPES or c < 1:
            raise ScanFormatError(name, f"PCD field {f!r}: unsupported TYPE {t} SIZE {s} COUNT {c}")
        dtypes.append(np.dtype(_PCD_TYPES[(t, s)]))
    (width,) = ints("WIDTH")[:1] or [0]
    (height,) = ints("HEIGHT", [1])[:1] or [0]
    if width <= 0 or height <= 0:
        raise ScanFormatError(name, f"PCD header: WIDTH {width} x HEIGHT {height} is empty")
    (points,) = ints("POINTS", [width * height])[:1] or [0]
    if points != width * height:
        raise ScanFormatError(
            name,
            f"PCD header: POINTS {points} does not match WIDTH x HEIGHT = {width}x{height} = "
            f"{width * height}",
        )
    encoding = (entries.get("DATA") or [""])[0].lower()
    if encoding not in ("ascii", "binary", "binary_compressed"):
        raise ScanFormatError(name, f"PCD header: unknown DATA {encoding!r}")
    header = _PcdHeader(fields, dtypes, counts, width, height, points, encoding, offset)
    if any(header.column(c) is None for c in "xyz"):
        raise ScanFormatError(name, f"PCD has no x, y, z fields (FIELDS {' '.join(fields)})")
    return header


def _pcd_table(data: bytes, header: _PcdHeader, name: str | Path) -> list[np.ndarray]:
    """The columns of an ASCII or binary PCD (one (N,) or (N, COUNT) array per field)."""
    n = header.points
    if header.encoding == "binary":
        row = header.row_dtype
        have = (len(data) - header.offset) // row.itemsize
        if have < n:
            raise ScanFormatError(
                name, f"truncated PCD: the header declares {n} points, the data holds {have}"
            )
        table = np.frombuffer(data, dtype=row, count=n, offset=header.offset)
        return [_native(table[f"f{i}"]) for i in range(len(header.fields))]
    try:
        text = data[header.offset :].decode("ascii")
    except UnicodeDecodeError:
        raise ScanFormatError(name, "PCD ASCII data holds non-ASCII bytes") from None
    width = sum(header.counts)
    values = np.zeros((0, width))
    if text.strip():
        try:
            values = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2, comments=None)
        except ValueError as exc:
            raise ScanFormatError(name, f"unreadable PCD ASCII data ({exc})") from None
    if values.shape[0] != n:
        raise ScanFormatError(
            name,
            f"{'truncated ' if values.shape[0] < n else ''}PCD: the header declares {n} "
            f"points, the ASCII data has {values.shape[0]} rows",
        )
    if values.shape[1] != width:
        raise ScanFormatError(
            name, f"PCD ASCII rows have {values.shape[1]} values, the header {width}"
        )
    columns, start = [], 0
    for dtype, count in zip(header.dtypes, header.counts, strict=True):
        col = values[:, start : start + count]
        columns.append((col[:, 0] if count == 1 else col).astype(dtype))
        start += count
    return columns


def _unpack_rgb(packed: np.ndarray | None) -> np.ndarray | None:
    """PCL's packed rgb (4 bytes, float32 or uint32 bits 0x00RRGGBB) -> (N, 3) uint8."""
    if packed is None or packed.itemsize != 4:
        return None
    bits = np.ascontiguousarray(packed).view(np.uint32)
    return np.stack([(bits >> 16) & 255, (bits >> 8) & 255, bits & 255], axis=-1).astype(np.uint8)


def _pcd_cloud_table(data: bytes, header: _PcdHeader, name: str | Path) -> _Cloud:
    columns = _pcd_table(data, header, name)

    def col(field: str) -> np.ndarray | None:
        i = header.column(field)
        return None if i is None else columns[i]

    xyz = np.stack([np.asarray(col(c)) for c in "xyz"], axis=-1)
    rgb = col("rgb")
    rgb = col("rgba") if rgb is None else rgb
    return _Cloud(xyz, col("intensity"), _unpack_rgb(rgb))


def _pcd_cloud_compressed(
    data: bytes, header: _PcdHeader, name: str | Path, file: Path | None
) -> _Cloud:
    """binary_compressed: LZF-compressed columns, decoded by open3d (numpy has no LZF)."""
    if len(data) < header.offset + 8:
        raise ScanFormatError(name, "truncated PCD: the compressed data is cut short")
    packed, unpacked = (int(v) for v in np.frombuffer(data, "<u4", 2, header.offset))
    if len(data) < header.offset + 8 + packed:
        raise ScanFormatError(name, "truncated PCD: the compressed data is cut short")
    expected = header.points * header.row_dtype.itemsize
    if unpacked != expected:
        raise ScanFormatError(
            name,
            f"PCD binary_compressed data unpacks to {unpacked} bytes, the header's "
            f"{header.points} points need {expected}",
        )
    o3d = import_open3d()
    with tempfile.TemporaryDirectory(prefix="binpose-pcd-") as tmp:
        if file is None:
            file = Path(tmp) / "upload.pcd"
            file.write_bytes(data)
        cloud = o3d.t.io.read_point_cloud(
            str(file), format="pcd", remove_nan_points=False, remove_infinite_points=False
        )
        attrs = {key: cloud.point[key].numpy() for key in cloud.point}
    xyz = attrs.get("positions")
    if xyz is None or xyz.shape != (header.points, 3):
        raise ScanFormatError(name, "unreadable PCD binary_compressed data (truncated or corrupt)")
    inten = attrs.get("intensity")
    return _Cloud(xyz, None if inten is None else inten.reshape(-1), attrs.get("colors"))


def read_pcd(
    data: bytes,
    name: str | Path = "<memory>",
    size: Size | None = None,
    check_size: SizeCheck | None = None,
    file: Path | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Parse an organised PCL point cloud (``.pcd``): ASCII, binary or binary_compressed.

    The text header is parsed here (``FIELDS``/``SIZE``/``TYPE``/``COUNT``, ``WIDTH`` x
    ``HEIGHT``, ``POINTS``, ``DATA``): readers of point clouds, open3d's included, return a
    flat list of points and drop the organisation. ASCII and binary data are read here with
    numpy, checked against ``POINTS`` (open3d fills the missing rows of a cut ASCII file with
    uninitialised memory and reports nothing). binary_compressed (LZF-compressed columns) is
    decoded by open3d's ``open3d.t.io.read_point_cloud(..., remove_nan_points=False,
    remove_infinite_points=False)``, which keeps every point in order, after the block sizes
    were checked here. ``VIEWPOINT`` is ignored: the points are taken as camera frame, mm.
    Fields used: ``x``, ``y``, ``z``, ``intensity``, ``rgb``/``rgba`` (PCL's packed 4 bytes).

    Args:
        data: the file's bytes.
        name: how to name the file in messages.
        size: (width, height) for an unorganised cloud (``HEIGHT 1``); when the file is
            organised too, both must agree.
        check_size: called with ``(width, height)`` before the points are decoded.
        file: the file on disk when there is one (binary_compressed: open3d reads it there
            instead of from a temporary copy).

    Returns:
        ``(xyz, intensity)``: (H, W, 3) float32 points, camera frame, mm, in row-major pixel
        order, as stored except that all-NaN points (PCL's "no measurement") are (0, 0, 0);
        (H, W) float32 in [0, 1] or None (module docstring).

    Raises:
        ScanFormatError: not a PCD, a bad or inconsistent header, truncated data, no size
            (:class:`MissingSizeError`), a point count that does not match the size.
    """
    header = _pcd_header(data, name)
    in_file = (header.width, header.height) if header.height > 1 else None
    w, h = _grid(
        name, header.points, in_file, "WIDTH x HEIGHT", _check_size_arg(size), _PCD_SIZE_HINT
    )
    if check_size is not None:
        check_size(w, h)
    if header.encoding == "binary_compressed":
        cloud = _pcd_cloud_compressed(data, header, name, file)
    else:
        cloud = _pcd_cloud_table(data, header, name)
    xyz, intensity = cloud.to_image(w, h)
    # PCL's "no measurement" is a point of three NaNs: unmeasured, like the dataset's
    # (0, 0, 0), not dropped (a NaN in only some coordinates is still dropped)
    unmeasured = np.isnan(xyz).all(axis=-1)
    if unmeasured.any():
        xyz = np.where(unmeasured[..., None], np.float32(0.0), xyz)
    return xyz, intensity


# -- PLY ------------------------------------------------------------------------------------
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_PLY_FORMATS = {"ascii": "", "binary_little_endian": "<", "binary_big_endian": ">"}
_WIDTH_HEIGHT_RE = re.compile(
    r"\bwidth\s*[=:]?\s*(\d+)\b.*?\bheight\s*[=:]?\s*(\d+)\b", re.IGNORECASE
)
_WIDTH_RE = re.compile(r"^width\s*[=:]?\s*(\d+)$", re.IGNORECASE)
_HEIGHT_RE = re.compile(r"^height\s*[=:]?\s*(\d+)$", re.IGNORECASE)
_PLY_SIZE_HINT = (
    "a comment or obj_info line 'width W height H', or PhoXi's element phoxi_frame_params"
)


@dataclass
class _PlyElement:
    name: str
    count: int
    props: list[tuple[str, str, str | None]]  # (name, value type, list-count type or None)

    @property
    def has_lists(self) -> bool:
        return any(p[2] is not None for p in self.props)

    def row_dtype(self, endian: str) -> np.dtype:
        return np.dtype([(p[0], endian + _PLY_TYPES[p[1]]) for p in self.props])

    def prop(self, name: str) -> str | None:
        """The property of that name (any case), as written, or None."""
        return next((p[0] for p in self.props if p[0].lower() == name), None)


def _ply_header(data: bytes, name: str | Path) -> tuple[str, list[str], list[_PlyElement], int]:
    """``(format, comment texts, elements, data offset)`` of a PLY file."""
    if not data.startswith((b"ply\n", b"ply\r\n")):
        raise ScanFormatError(name, "not a PLY file (it does not start with the line 'ply')")
    lines, offset = _header_lines(data, name, b"end_header", "PLY")
    fmt, comments, elements = None, [], []
    for line in lines[1:-1]:
        key, _, rest = line.replace("\t", " ").partition(" ")
        words = rest.split()
        if key in ("comment", "obj_info"):
            comments.append(rest.strip())
        elif key == "format" and words and words[0] in _PLY_FORMATS:
            fmt = words[0]
        elif key == "element" and len(words) == 2 and words[1].isdigit():
            elements.append(_PlyElement(words[0], int(words[1]), []))
        elif (
            key == "property"
            and elements
            and len(words) >= 2
            and words[-1] in (prop[0] for prop in elements[-1].props)
        ):
            raise ScanFormatError(
                name, f"PLY header: element {elements[-1].name!r} repeats property {words[-1]!r}"
            )
        elif key == "property" and elements and len(words) == 2 and words[0] in _PLY_TYPES:
            elements[-1].props.append((words[1], words[0], None))
        elif (
            key == "property" and elements and len(words) == 4 and words[0] == "list"
            and words[1] in _PLY_TYPES and words[2] in _PLY_TYPES
        ):  # fmt: skip
            elements[-1].props.append((words[3], words[2], words[1]))
        elif line:
            raise ScanFormatError(name, f"PLY header: cannot read the line {line[:80]!r}")
    if fmt is None:
        raise ScanFormatError(
            name, "PLY header has no 'format ascii|binary_little_endian|binary_big_endian'"
        )
    return fmt, comments, elements, offset


def _size_in_comments(comments: list[str]) -> Size | None:
    """``width W height H`` on one line (``=``/``:`` allowed, e.g. PhoXi's ``Width = 2064;
    Height = 1544``), or ``width W`` and ``height H`` on lines of their own."""
    w = h = None
    for text in comments:
        m = _WIDTH_HEIGHT_RE.search(text)
        if m is not None:
            return int(m.group(1)), int(m.group(2))
        mw, mh = _WIDTH_RE.match(text.strip()), _HEIGHT_RE.match(text.strip())
        w = int(mw.group(1)) if mw else w
        h = int(mh.group(1)) if mh else h
    return (w, h) if w and h else None


class _PlyData:
    """The rows of a PLY's elements: numpy views (binary) or text lines (ASCII)."""

    def __init__(self, data: bytes, name: str | Path, fmt: str, elements: list, offset: int):
        self.name, self.fmt, self.elements = name, fmt, elements
        self.endian = _PLY_FORMATS[fmt]
        self.tables: dict[str, np.ndarray | list[str]] = {}  # element -> rows
        if self.endian:
            self._locate_binary(data, offset)
        else:
            self._locate_ascii(data, offset)

    def _locate_binary(self, data: bytes, offset: int) -> None:
        for el in self.elements:
            if el.has_lists:
                if el.count:
                    return  # rows of variable length: what follows cannot be located
                continue
            row = el.row_dtype(self.endian)
            end = offset + el.count * row.itemsize
            if end > len(data):
                raise ScanFormatError(
                    self.name,
                    f"truncated PLY: the file ends inside element {el.name!r} ({el.count} "
                    f"rows of {row.itemsize} bytes declared)",
                )
            self.tables[el.name] = np.frombuffer(data, row, count=el.count, offset=offset)
            offset = end

    def _locate_ascii(self, data: bytes, offset: int) -> None:
        try:
            text = data[offset:].decode("ascii")
        except UnicodeDecodeError:
            raise ScanFormatError(self.name, "PLY ASCII data holds non-ASCII bytes") from None
        lines = [ln for ln in text.splitlines() if ln.strip()]
        start = 0
        for el in self.elements:
            rows = lines[start : start + el.count]
            if len(rows) < el.count:
                raise ScanFormatError(
                    self.name,
                    f"truncated PLY: element {el.name!r} declares {el.count} rows, the file "
                    f"holds {len(rows)}",
                )
            self.tables[el.name] = rows
            start += el.count

    def column_table(self, el: _PlyElement) -> dict[str, np.ndarray]:
        """The element's scalar properties by name (its rows must be located)."""
        table = self.tables[el.name]
        if isinstance(table, np.ndarray):
            return {p[0]: _native(table[p[0]]) for p in el.props}
        if el.has_lists:
            raise ScanFormatError(
                self.name, f"PLY element {el.name!r} has list properties; not supported"
            )
        if not table:
            return {p[0]: np.zeros(0, _PLY_TYPES[p[1]]) for p in el.props}
        try:
            values = np.loadtxt(table, dtype=np.float64, ndmin=2, comments=None)
        except ValueError as exc:
            raise ScanFormatError(self.name, f"unreadable PLY ASCII data ({exc})") from None
        if values.shape[1] != len(el.props):
            raise ScanFormatError(
                self.name,
                f"PLY element {el.name!r}: rows have {values.shape[1]} values, the header "
                f"{len(el.props)} properties",
            )
        return {p[0]: values[:, i].astype(_PLY_TYPES[p[1]]) for i, p in enumerate(el.props)}

    def phoxi_size(self) -> Size | None:
        """PhoXi's ``phoxi_frame_params`` ``frame_width`` x ``frame_height``, or None."""
        el = next((e for e in self.elements if e.name == "phoxi_frame_params"), None)
        if el is None or el.count < 1 or el.name not in self.tables:
            return None
        pw, ph = el.prop("frame_width"), el.prop("frame_height")
        if pw is None or ph is None or el.has_lists:
            return None
        cols = self.column_table(el)
        w, h = int(cols[pw][0]), int(cols[ph][0])
        return (w, h) if w > 0 and h > 0 else None


def read_ply(
    data: bytes,
    name: str | Path = "<memory>",
    size: Size | None = None,
    check_size: SizeCheck | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Parse an organised PLY point cloud as PhoXi Control writes it.

    One ``vertex`` per pixel in row-major order (pixel (u, v) is vertex ``v * W + u``),
    ``x``, ``y``, ``z`` in mm in the camera frame, (0, 0, 0) for pixels without a
    measurement; other vertex properties (normals, ``Depth32``, ...) are ignored. ASCII and
    binary (little or big endian) files; the vertex element must have no list property and
    must not follow an element with list properties (faces).

    The pixel grid, in this order of precedence (when the file gives it and ``size`` is
    given too, both must agree):

    1. a header ``comment`` or ``obj_info`` line with ``width W`` and ``height H`` (any case,
       with an optional ``=`` or ``:``; e.g. ``comment width 2064 height 1544`` or
       ``obj_info Photoneo PLY PointCloud (Width = 2064; Height = 1544; Ordered)``), or two
       such lines, one ``width W`` and one ``height H``;
    2. PhoXi's element ``phoxi_frame_params`` (its ``frame_width`` and ``frame_height``);
    3. the ``size`` argument.

    Args:
        data: the file's bytes.
        name: how to name the file in messages.
        size: (width, height) when the file does not say.
        check_size: called with ``(width, height)`` before the points are decoded.

    Returns:
        ``(xyz, intensity)``: (H, W, 3) float32 points, camera frame, mm, as stored;
        (H, W) float32 in [0, 1] from ``intensity``, else ``red``/``green``/``blue``, else
        ``Texture32``, or None (module docstring).

    Raises:
        ScanFormatError: not a PLY, a bad header, no vertex x/y/z, truncated data, no size
            (:class:`MissingSizeError`), a vertex count that does not match the size.
    """
    fmt, comments, elements, offset = _ply_header(data, name)
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertex is None or any(vertex.prop(c) is None for c in "xyz"):
        raise ScanFormatError(name, "PLY has no element vertex with properties x, y, z")
    if vertex.has_lists:
        raise ScanFormatError(name, "PLY vertex element has list properties; not supported")
    in_file, source = _size_in_comments(comments), "header comment"
    rows = None  # the header's size is checked before the data is looked at
    if in_file is None:
        rows = _PlyData(data, name, fmt, elements, offset)
        in_file, source = rows.phoxi_size(), "phoxi_frame_params"
    w, h = _grid(name, vertex.count, in_file, source, _check_size_arg(size), _PLY_SIZE_HINT)
    if check_size is not None:
        check_size(w, h)
    rows = rows or _PlyData(data, name, fmt, elements, offset)
    if vertex.name not in rows.tables:
        raise ScanFormatError(
            name, "PLY vertex element follows an element with list properties; not supported"
        )
    cols = rows.column_table(vertex)

    def col(prop: str) -> np.ndarray | None:
        key = vertex.prop(prop)
        return None if key is None else cols[key]

    xyz = np.stack([np.asarray(col(c)) for c in "xyz"], axis=-1)
    r, g, b = (col(c) for c in ("red", "green", "blue"))
    rgb = None if r is None or g is None or b is None else np.stack([r, g, b], axis=-1)
    inten = col("intensity")
    if inten is None and rgb is None:
        inten = col("texture32")
    return _Cloud(xyz, inten, rgb).to_image(w, h)


# -- one reader -----------------------------------------------------------------------------
def intensity_beside(exr: str | Path) -> Path | None:
    """The intensity PNG of an EXR that is not named as in the dataset, or None.

    With ``base`` the EXR's stem less a final ``_positions``: the first that exists of
    ``<base>_intensitymap.png``, ``<base>_intensity.png``, ``<base>_colors.png`` and
    ``<base>.png`` (``scan7.exr`` -> ``scan7_intensitymap.png``, ..., ``scan7.png``). Any
    other PNG in the folder is not taken.
    """
    exr = Path(exr)
    stem = exr.stem
    base = stem[: -len("_positions")] if stem.lower().endswith("_positions") else stem
    for suffix in ("_intensitymap", "_intensity", "_colors", ""):
        candidate = exr.with_name(f"{base}{suffix}.png")
        if candidate.is_file():
            return candidate
    return None


def _read_other_exr(
    path: Path, z_range_mm: tuple[float, float] | None, check_size: SizeCheck | None
) -> Scan:
    xyz = read_positions_exr(path, check_size)
    if check_size is not None:
        check_size(xyz.shape[1], xyz.shape[0])
    png = intensity_beside(path)
    gray = None
    if png is not None:
        gray = read_intensity_png(png)
        if gray.shape != xyz.shape[:2]:
            raise ScanFormatError(
                png,
                f"intensity is {gray.shape[1]}x{gray.shape[0]} but the positions are "
                f"{xyz.shape[1]}x{xyz.shape[0]} (width x height); they must match",
            )
    scan = scan_from_arrays(xyz, gray, path=path, z_range_mm=z_range_mm)
    return dataclasses.replace(scan, positions_path=path, intensity_path=png)


def _decode(
    data: bytes,
    kind: str,
    name: str | Path,
    size: Size | None,
    check_size: SizeCheck | None,
    file: Path | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """(H, W, 3) float32 points (camera frame, mm, as stored) and (H, W) intensity or None."""
    if kind == "exr":
        xyz = decode_positions_exr_raw(data, str(name), check_size)
        if check_size is not None:
            check_size(xyz.shape[1], xyz.shape[0])
        return xyz, None
    if kind in ("npy", "npz"):
        return decode_scan_array(data, name, check_size)
    if kind == "pcd":
        return read_pcd(data, name, size, check_size, file)
    return read_ply(data, name, size, check_size)


def _not_a_scan(name: str | Path) -> ScanFormatError:
    return ScanFormatError(
        name,
        "not a scan file: expected a dataset annotation scan_NNN.txt, an EXR, a NumPy .npy/"
        ".npz, a PCD or a PLY point cloud",
    )


def read_any_scan(
    path: str | Path,
    size: Size | None = None,
    z_range_mm: tuple[float, float] | None = None,
    check_size: SizeCheck | None = None,
) -> Scan:
    """Read one scan file of any supported format (module docstring).

    Args:
        path: the file. ``scan_NNN*.txt`` and ``scan_NNN_positions.exr`` are the dataset's
            (:func:`binpose.scans.read_scan`: annotation and intensity PNG beside); another
            ``.exr``, ``.npy``, ``.npz``, ``.pcd`` or ``.ply`` (any case) is read as that
            format; any other name by its content (:func:`scan_kind`).
        size: (width, height) in pixels for a point cloud that does not carry it (a PLY
            without width/height, a PCD with ``HEIGHT 1``); must agree with the file's
            when it has one; not used by the formats holding an image (EXR, .npy, .npz).
        z_range_mm: the scanner's working range on Z (mm); None: the PhoXi range.
        check_size: called with ``(width, height)`` before the pixels are decoded; it may
            raise (e.g. a pixel limit).

    Returns:
        A :class:`Scan`: ``xyz`` (H, W, 3) float32, camera frame, mm (invalid = 0),
        ``valid`` (H, W), ``intensity`` (H, W) float32 in [0, 1] or None, ``dropped``;
        annotation fields only for the dataset's files. ``path`` and ``positions_path`` are
        the file (the annotation for an annotated dataset scan).

    Raises:
        ScanFormatError: one line naming the file: missing, unreadable or truncated, not a
            scan, wrong shapes, no size (:class:`MissingSizeError`), a point count that
            does not match the size.
        ValueError: ``size`` is not two positive ints.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".txt" or _POSITIONS_RE.match(path.name):
        return read_scan(path, z_range_mm=z_range_mm)
    if not path.is_file():
        raise ScanFormatError(path, "not a file" if path.exists() else "file not found")
    if suffix == ".exr":
        return _read_other_exr(path, z_range_mm, check_size)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScanFormatError(path, f"cannot read the file ({exc.strerror or exc})") from None
    kind = _KIND_OF_SUFFIX.get(suffix) or scan_kind(data)
    if kind is None:
        raise _not_a_scan(path)
    if kind == "exr":
        return _read_other_exr(path, z_range_mm, check_size)
    try:
        xyz, gray = _decode(data, kind, path, size, check_size, file=path)
    except MemoryError:  # a header claiming more pixels than this machine holds
        raise ScanFormatError(path, "the file claims a scan too large to hold in memory") from None
    scan = scan_from_arrays(xyz, gray, path=path, z_range_mm=z_range_mm)
    return dataclasses.replace(scan, positions_path=path)


def decode_any_scan(
    data: bytes,
    name: str | Path = "<memory>",
    size: Size | None = None,
    z_range_mm: tuple[float, float] | None = None,
    check_size: SizeCheck | None = None,
) -> Scan:
    """A scan from a file's bytes (an upload), its format told by its content.

    Args:
        data: the bytes of an EXR, ``.npy``, ``.npz``, ``.pcd`` or ``.ply``
            (:func:`scan_kind`).
        name: how to name the input in messages; also the returned scan's ``path``.
        size, z_range_mm, check_size: as :func:`read_any_scan`.

    Returns:
        A :class:`Scan` without annotation or intensity path: ``xyz`` (H, W, 3) float32,
        camera frame, mm, ``valid``, ``intensity`` or None, ``dropped``.

    Raises:
        ScanFormatError: as :func:`read_any_scan`.
    """
    if not data:
        raise ScanFormatError(name, "empty file (0 bytes)")
    kind = scan_kind(data)
    if kind is None:
        raise _not_a_scan(name)
    xyz, gray = _decode(data, kind, name, size, check_size)
    return scan_from_arrays(xyz, gray, path=name, z_range_mm=z_range_mm)


# -- many files -----------------------------------------------------------------------------
def _natural_key(path: Path) -> tuple:
    """``scan_2`` before ``scan_10``: digit runs compare as numbers, part by part."""
    return tuple(
        tuple((0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", part))
        for part in path.parts
    )


def _scans_in_folder(root: Path) -> list[Path]:
    found = []
    for folder, dirs, files in os.walk(root, followlinks=False):
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        names = {f for f in files if not f.startswith(".")}
        for f in names:
            lower = f.lower()
            suffix = os.path.splitext(lower)[1]
            m = _POSITIONS_RE.match(f)
            if _ANNOTATION_RE.match(f) or suffix in (".npy", ".npz", ".pcd", ".ply"):
                found.append(Path(folder) / f)
            elif m is not None:
                if f"{m.group(1)}.txt" not in names:
                    found.append(Path(folder) / f)
            elif suffix == ".exr" and not lower.endswith("_normals.exr"):
                found.append(Path(folder) / f)
    return sorted(found, key=lambda p: _natural_key(p.relative_to(root)))


def _scan_key(path: Path) -> tuple[Path, str]:
    """The same key for a dataset scan's annotation and positions EXR."""
    m = _ANNOTATION_RE.match(path.name) or _POSITIONS_RE.match(path.name)
    folder = path.parent.resolve()
    return (folder, m.group(1)) if m is not None else (folder, path.name)


def collect_scan_paths(paths: Iterable[str | Path]) -> list[Path]:
    """The scan files named by command-line arguments: files as given, folders searched.

    A folder gives every scan below it (recursively; hidden files and folders skipped),
    sorted by path with numbers in natural order (``scan_2`` before ``scan_10``):

    - the dataset's annotations ``scan_NNN.txt`` (not ``scan_NNN_bad.txt``,
      ``prediction_scan_NNN.txt`` or other ``.txt``);
    - positions EXRs ``scan_NNN_positions.exr`` whose ``scan_NNN.txt`` is absent, and any
      other ``.exr`` except ``*_normals.exr``;
    - every ``.npy``, ``.npz``, ``.pcd`` and ``.ply``.

    Each scan comes once, in the order of the arguments: a dataset scan's ``scan_NNN.txt``
    and ``scan_NNN_positions.exr`` are one scan (its annotation is kept), and a file named
    twice, or both directly and through its folder, is listed at its first place.

    Args:
        paths: files and folders.

    Returns:
        The scan files, for :func:`read_any_scan`.

    Raises:
        ScanFormatError: a path that does not exist, or a folder without any scan file.
    """
    out: list[Path] = []
    where: dict[tuple[Path, str], int] = {}
    for given in paths:
        p = Path(given)
        if p.is_dir():
            found = _scans_in_folder(p)
            if not found:
                raise ScanFormatError(
                    p,
                    "no scan files in this folder (looked for scan_NNN.txt, .exr, .npy, "
                    ".npz, .pcd and .ply below it)",
                )
        elif p.exists():
            found = [p]
        else:
            raise ScanFormatError(p, "no such file or folder")
        for f in found:
            key = _scan_key(f)
            if key not in where:
                where[key] = len(out)
                out.append(f)
            elif f.suffix == ".txt" and out[where[key]].suffix != ".txt":
                out[where[key]] = f  # the annotation stands for its scan
    return out
