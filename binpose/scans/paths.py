"""File names of the bin dataset: one scan is a family of files sharing ``scan_NNN``.

A scan ``scan_003`` in a scene folder consists of ``scan_003.txt`` (annotation; variants
such as ``scan_003_bad.txt`` mark annotations that failed), ``scan_003_positions.exr``,
``scan_003_intensitymap.png`` (real) or ``scan_003_colors.png`` (synthetic), optionally
``scan_003_normals.exr``; a method's output sits beside as ``prediction_scan_003.txt``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from binpose.errors import ScanFormatError

__all__ = [
    "SYNTHETIC_FLAG",
    "ScanFiles",
    "scan_files",
    "scan_name",
]

SYNTHETIC_FLAG = "synthetic"
"""Name of the empty flag file that marks a synthetic scene folder."""

_ANNOTATION_RE = re.compile(r"^(scan_\d+)(.*)\.txt$")
_POSITIONS_RE = re.compile(r"^(scan_\d+)_positions\.exr$")


def scan_name(index: int) -> str:
    """``scan_NNN`` for a scan number (3 digits, as in the dataset; more when >= 1000)."""
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise ValueError(f"scan index must be a non-negative int, got {index!r}")
    return f"scan_{index:03d}"


@dataclass(frozen=True)
class ScanFiles:
    """The paths of one scan's files (they need not exist).

    Attributes:
        base: ``scan_NNN``.
        scene_dir: the scene folder.
        annotation: ``scan_NNN{suffix}.txt`` (the one asked for; suffix ``""`` by default).
    """

    base: str
    scene_dir: Path
    annotation: Path

    @property
    def positions(self) -> Path:
        return self.scene_dir / f"{self.base}_positions.exr"

    @property
    def normals(self) -> Path:
        return self.scene_dir / f"{self.base}_normals.exr"

    @property
    def intensitymap(self) -> Path:
        return self.scene_dir / f"{self.base}_intensitymap.png"

    @property
    def colors(self) -> Path:
        return self.scene_dir / f"{self.base}_colors.png"

    @property
    def prediction(self) -> Path:
        return self.scene_dir / f"prediction_{self.base}.txt"

    @property
    def synthetic_flag(self) -> Path:
        return self.scene_dir / SYNTHETIC_FLAG

    def intensity_source(self) -> Path | None:
        """The intensity PNG that exists: ``intensitymap`` first, then ``colors``; or None."""
        for p in (self.intensitymap, self.colors):
            if p.is_file():
                return p
        return None


def scan_files(path: str | Path) -> ScanFiles:
    """The file family of the scan that ``path`` (annotation ``.txt`` or positions EXR) names.

    Raises:
        ScanFormatError: when the name is neither ``scan_NNN*.txt`` nor
            ``scan_NNN_positions.exr``.
    """
    path = Path(path)
    m = _ANNOTATION_RE.match(path.name)
    if m is not None:
        return ScanFiles(base=m.group(1), scene_dir=path.parent, annotation=path)
    m = _POSITIONS_RE.match(path.name)
    if m is not None:
        base = m.group(1)
        return ScanFiles(base=base, scene_dir=path.parent, annotation=path.parent / f"{base}.txt")
    raise ScanFormatError(
        path,
        "not a scan file name: expected an annotation scan_NNN.txt or a positions EXR "
        "scan_NNN_positions.exr",
    )
