"""PCL point clouds (``.pcd``): ASCII, binary and binary_compressed, organised."""

from __future__ import annotations

import io
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from binpose._deps import import_open3d
from binpose.errors import ScanFormatError
from binpose.scans.arrays import SizeCheck
from binpose.scans.formats._common import (
    Cloud,
    Size,
    check_size_arg,
    grid_size,
    header_lines,
    native_order,
    scan_kind,
)

__all__ = ["read_pcd"]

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


def _pcd_header(data: bytes, name: str | Path) -> _PcdHeader:
    if scan_kind(data) != "pcd":
        raise ScanFormatError(
            name, "not a PCD file (its header does not begin with VERSION or FIELDS)"
        )
    lines, offset = header_lines(data, name, b"DATA", "PCD")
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
        return [native_order(table[f"f{i}"]) for i in range(len(header.fields))]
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


def _pcd_cloud_table(data: bytes, header: _PcdHeader, name: str | Path) -> Cloud:
    columns = _pcd_table(data, header, name)

    def col(field: str) -> np.ndarray | None:
        i = header.column(field)
        return None if i is None else columns[i]

    xyz = np.stack([np.asarray(col(c)) for c in "xyz"], axis=-1)
    rgb = col("rgb")
    rgb = col("rgba") if rgb is None else rgb
    return Cloud(xyz, col("intensity"), _unpack_rgb(rgb))


def _pcd_cloud_compressed(
    data: bytes, header: _PcdHeader, name: str | Path, file: Path | None
) -> Cloud:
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
    return Cloud(xyz, None if inten is None else inten.reshape(-1), attrs.get("colors"))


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
    w, h = grid_size(
        name, header.points, in_file, "WIDTH x HEIGHT", check_size_arg(size), _PCD_SIZE_HINT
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
