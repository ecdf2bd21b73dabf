"""PLY point clouds as PhoXi Control writes them: one vertex per pixel, row-major."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from binpose.errors import ScanFormatError
from binpose.scans.arrays import SizeCheck
from binpose.scans.formats._common import (
    Cloud,
    Size,
    check_size_arg,
    grid_size,
    header_lines,
    native_order,
)

__all__ = ["read_ply"]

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
    lines, offset = header_lines(data, name, b"end_header", "PLY")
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
            return {p[0]: native_order(table[p[0]]) for p in el.props}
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
    w, h = grid_size(name, vertex.count, in_file, source, check_size_arg(size), _PLY_SIZE_HINT)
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
    return Cloud(xyz, inten, rgb).to_image(w, h)
