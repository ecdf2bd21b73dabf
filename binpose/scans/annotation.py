"""The annotation ``scan_NNN.txt`` (and ``prediction_scan_NNN.txt``).

Format (read off the reference code, see ``docs/contracts.md``):

- line 1: the 4x4 transform ``T_cam_bin`` (bin model frame -> camera frame, mm) as 16
  numbers separated by single spaces, **column-major**:
  ``R00 R10 R20 0  R01 R11 R21 0  R02 R12 R22 0  tx ty tz 1``;
- line 2: unused by every loader (binpose writes it empty; the reference loader skips two
  lines before the corners either way);
- lines 3-10 (real scans): the 8 corners of the bin model's bounding box in the camera
  frame, one ``x,y,z`` per line (mm). Synthetic annotations have none.

Some human annotations are left-handed (det R = -1); :func:`binpose.symmetry.det_fix`
negates the y column, and the original is kept beside the fixed transform.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from binpose.errors import ScanFormatError
from binpose.io_utils import atomic_write_text
from binpose.pose import Pose
from binpose.symmetry import BIN_SYMMETRY, SymmetryGroup, det_fix

__all__ = [
    "Annotation",
    "format_annotation",
    "format_number",
    "format_transform_line",
    "parse_annotation",
    "read_annotation",
    "write_annotation",
]

BOTTOM_ROW_ATOL = 1e-6
"""How far the parsed bottom row may be from (0, 0, 0, 1) (text written with 6+ digits)."""


@dataclass(frozen=True)
class Annotation:
    """A parsed annotation.

    Attributes:
        path: the file it came from.
        T_cam_bin: (4, 4) float64 after the det fix (proper rotation when the file's is a
            rotation or a reflection).
        T_cam_bin_original: (4, 4) float64 exactly as written.
        det_fixed: True when det(R) < 0 and the y column was negated.
        corners: (8, 3) float64 camera-frame corners (mm), or None when absent.
    """

    path: Path
    T_cam_bin: np.ndarray
    T_cam_bin_original: np.ndarray
    det_fixed: bool
    corners: np.ndarray | None

    def pose(
        self, source: str = "annotation", symmetry: SymmetryGroup = BIN_SYMMETRY, **kwargs: Any
    ) -> Pose:
        """The annotated (det-fixed) pose as a :class:`~binpose.pose.Pose`.

        Args:
            source: its label (``"annotation"``; e.g. ``"file"`` for a prediction file).
            symmetry: the bin's symmetry group (errors against it are the minimum over it).
            **kwargs: further :class:`~binpose.pose.Pose` fields.

        Returns:
            ``Pose(source, R_cam_bin, t_cam_bin_mm)`` of :attr:`T_cam_bin` (bin -> camera,
            mm), with ``path`` the file it came from.
        """
        kwargs.setdefault("path", str(self.path))
        return Pose.from_transform(self.T_cam_bin, source, symmetry=symmetry, **kwargs)


def format_number(x: float) -> str:
    """Shortest text that parses back to exactly the same float64 (Python's ``repr``)."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"cannot write a non-finite number ({x}) into an annotation")
    if x == 0.0:
        return "0"  # also turns -0.0 into 0
    if x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def format_transform_line(T: np.ndarray) -> str:
    """Line 1 of an annotation: the 16 numbers of ``T`` (4, 4), column-major, single spaces."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"transform must be (4, 4), got {T.shape}")
    return " ".join(format_number(v) for v in T.T.reshape(-1))


def format_annotation(T_cam_bin: np.ndarray, corners: np.ndarray | None = None) -> str:
    """The full text of an annotation file.

    Args:
        T_cam_bin: (4, 4) bin -> camera, mm.
        corners: (8, 3) camera-frame corners (mm) or None.
    """
    lines = [format_transform_line(T_cam_bin), ""]
    if corners is not None:
        c = np.asarray(corners, dtype=np.float64)
        if c.shape != (8, 3):
            raise ValueError(f"corners must be (8, 3), got {c.shape}")
        lines.extend(",".join(format_number(v) for v in row) for row in c)
    return "\n".join(lines) + "\n"


def _parse_float(token: str, path: Path, line_no: int) -> float:
    try:
        value = float(token)
    except ValueError:
        raise ScanFormatError(path, f"line {line_no}: {token!r} is not a number") from None
    if not math.isfinite(value):
        raise ScanFormatError(path, f"line {line_no}: non-finite value {token!r}")
    return value


def parse_annotation(text: str, path: str | Path = "<annotation>") -> Annotation:
    """Parse the text of an annotation file.

    Raises:
        ScanFormatError: naming ``path`` and the line: empty file, not 16 numbers on line 1,
            non-numeric or non-finite values, a bottom row that is not (0, 0, 0, 1), corner
            lines that are not eight ``x,y,z`` triples.
    """
    path = Path(path)
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise ScanFormatError(path, "line 1: empty; expected the 16 numbers of the transform")
    tokens = lines[0].split()
    if len(tokens) != 16:
        raise ScanFormatError(
            path, f"line 1: expected 16 numbers (4x4 transform, column-major), found {len(tokens)}"
        )
    values = [_parse_float(t, path, 1) for t in tokens]
    T = np.array(values, dtype=np.float64).reshape(4, 4).T
    if not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0), rtol=0.0, atol=BOTTOM_ROW_ATOL):
        raise ScanFormatError(
            path,
            "line 1: bottom row of the transform must be (0, 0, 0, 1) (numbers 4, 8, 12, 16 "
            f"of the column-major list), found {tuple(float(v) for v in T[3])}",
        )
    T_fixed, fixed = det_fix(T)

    corner_lines = [(i + 1, ln) for i, ln in enumerate(lines) if i >= 2 and ln.strip()]
    corners = None
    if corner_lines:
        if len(corner_lines) != 8:
            raise ScanFormatError(
                path,
                f"lines 3-10: expected 8 corner lines 'x,y,z', found {len(corner_lines)} "
                f"(lines {corner_lines[0][0]}-{corner_lines[-1][0]})",
            )
        rows = []
        for line_no, ln in corner_lines:
            parts = ln.split(",")
            if len(parts) != 3:
                raise ScanFormatError(
                    path, f"line {line_no}: expected a corner 'x,y,z', found {ln.strip()!r}"
                )
            rows.append([_parse_float(p.strip(), path, line_no) for p in parts])
        corners = np.array(rows, dtype=np.float64)
    return Annotation(
        path=path, T_cam_bin=T_fixed, T_cam_bin_original=T, det_fixed=fixed, corners=corners
    )


def read_annotation(path: str | Path) -> Annotation:
    """Read and parse ``scan_NNN.txt`` (see :func:`parse_annotation`)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScanFormatError(path, "annotation file not found") from None
    except OSError as exc:
        raise ScanFormatError(path, f"cannot read annotation ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ScanFormatError(path, "annotation is not text (not UTF-8/ASCII)") from None
    return parse_annotation(text, path)


def write_annotation(
    path: str | Path, T_cam_bin: np.ndarray, corners: np.ndarray | None = None
) -> Path:
    """Write an annotation file atomically (format: see the module docstring).

    Numbers are written with Python's shortest round-trip form, so float64 -> text ->
    float64 is exact.
    """
    path = Path(path)
    atomic_write_text(path, format_annotation(T_cam_bin, corners))
    return path
