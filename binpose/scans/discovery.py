"""Find the scans of a dataset root: ``<root>/<scene>/scan_NNN.txt``, in a fixed order.

Rules (those of the reference code's ``generate_dataset``, made deterministic):

- one level of scene folders below the root (hidden folders are ignored);
- annotation files are ``scan_NNN.txt``; a name containing ``pred``, ``icp`` or
  ``refined`` is a method's output, one containing ``bad``, ``ish`` or ``catas`` an
  annotation marked as failed: both are skipped, as is any other ``.txt`` (e.g. notes),
  each with its reason;
- a positions EXR that has no annotation at all is reported as skipped too;
- order: scene folders sorted by name, then scans by number (``scan_2`` before
  ``scan_10``). The reference used ``os.listdir`` order, which differs between machines;
  sorting makes the index-based split reproducible.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path

from binpose.errors import DataRootError
from binpose.scans.paths import SYNTHETIC_FLAG, scan_files
from binpose.scans.reader import read_scan
from binpose.scans.types import Scan

__all__ = [
    "FAILED_MARKERS",
    "OUTPUT_MARKERS",
    "Discovery",
    "ScanEntry",
    "SkippedFile",
    "discover",
    "skip_reason",
]

OUTPUT_MARKERS = ("pred", "icp", "refined")
"""Substrings of file names that mark a method's output, not an annotation."""

FAILED_MARKERS = ("bad", "ish", "catas")
"""Substrings of annotation names marking failed annotations (``_bad``, ``_ish``, ...)."""

_ANNOTATION_RE = re.compile(r"^scan_(\d+)\.txt$")
_POSITIONS_RE = re.compile(r"^(scan_\d+)_positions\.exr$")
_ANY_SCAN_TXT_RE = re.compile(r"^(scan_\d+).*\.txt$")


@dataclass(frozen=True)
class ScanEntry:
    """One annotated scan found in a dataset root (paths absolute or as given).

    Attributes:
        root: the dataset root it was found in.
        scene: the scene folder's name.
        txt_path: the annotation ``scan_NNN.txt`` (pass it to :func:`read_scan`).
        positions_path: ``scan_NNN_positions.exr`` (may be missing: ``data check`` says so).
        intensity_path: the intensity/colors PNG when one exists, else None.
        synthetic: the scene folder holds the ``synthetic`` flag file.
        order: position in the root's sorted order (the split index).
        split: ``"train"``, ``"val"``, ``"test"`` once assigned, else None.
    """

    root: Path
    scene: str
    txt_path: Path
    positions_path: Path
    intensity_path: Path | None
    synthetic: bool
    order: int
    split: str | None = None

    @property
    def path(self) -> Path:
        """The path to give :func:`binpose.scans.read_scan`."""
        return self.txt_path

    @property
    def scene_dir(self) -> Path:
        return self.txt_path.parent

    def with_split(self, split: str | None) -> ScanEntry:
        return replace(self, split=split)

    def read(self) -> Scan:
        """Read the scan (:func:`binpose.scans.read_scan`)."""
        return read_scan(self.txt_path)


@dataclass(frozen=True)
class SkippedFile:
    """A file that discovery left out, and why."""

    path: Path
    reason: str


@dataclass
class Discovery:
    """The result of :func:`discover`: entries in order and the skipped files."""

    root: Path
    entries: list[ScanEntry]
    skipped: list[SkippedFile]
    scenes: list[str]

    def scene_counts(self) -> dict[str, int]:
        """Number of annotated scans per scene folder (every scene, zeros included)."""
        counts = dict.fromkeys(self.scenes, 0)
        for e in self.entries:
            counts[e.scene] += 1
        return counts

    def synthetic_scenes(self) -> set[str]:
        return {s for s in self.scenes if (self.root / s / SYNTHETIC_FLAG).is_file()}


def skip_reason(name: str) -> str | None:
    """Why a ``.txt`` file name is not an annotation to use, or None when it is one."""
    for marker in OUTPUT_MARKERS:
        if marker in name:
            return f"method output (name contains {marker!r})"
    for marker in FAILED_MARKERS:
        if marker in name:
            return f"annotation marked as failed (name contains {marker!r})"
    if _ANNOTATION_RE.match(name) is None:
        return "not an annotation file name (expected scan_NNN.txt)"
    return None


def _scan_key(path: Path) -> tuple[int, str]:
    m = _ANNOTATION_RE.match(path.name)
    return (int(m.group(1)) if m else -1, path.name)


def discover(root: str | Path) -> Discovery:
    """List the annotated scans of one dataset root.

    Args:
        root: a folder holding scene folders (``VISIGRAPP_TRAIN/GrayBoxPad/scan_000.txt``).

    Returns:
        A :class:`Discovery` with entries in deterministic order (``order`` = position).

    Raises:
        DataRootError: when ``root`` does not exist or is not a folder.
    """
    root = Path(root)
    if not root.exists():
        raise DataRootError(f"{root}: dataset root not found")
    if not root.is_dir():
        raise DataRootError(f"{root}: dataset root is not a folder")
    try:
        return _discover(root)
    except OSError as exc:
        raise DataRootError(f"{exc.filename or root}: cannot list ({exc.strerror})") from None


def _discover(root: Path) -> Discovery:
    skipped: list[SkippedFile] = []
    for f in sorted(root.iterdir()):
        if f.is_file() and _ANY_SCAN_TXT_RE.match(f.name):
            skipped.append(
                SkippedFile(f, "scan file directly in the root; scans must sit in scene folders")
            )
    scenes = sorted(d.name for d in root.iterdir() if d.is_dir() and not d.name.startswith("."))
    entries: list[ScanEntry] = []
    for scene in scenes:
        scene_dir = root / scene
        synthetic = (scene_dir / SYNTHETIC_FLAG).is_file()
        files = sorted(p for p in scene_dir.iterdir() if p.is_file())
        bases_with_txt: set[str] = set()
        good: list[Path] = []
        for f in files:
            if f.suffix != ".txt":
                continue
            m = _ANY_SCAN_TXT_RE.match(f.name)
            if m and not any(k in f.name for k in OUTPUT_MARKERS):
                bases_with_txt.add(m.group(1))
            reason = skip_reason(f.name)
            if reason is None:
                good.append(f)
            else:
                skipped.append(SkippedFile(f, reason))
        for f in files:
            m = _POSITIONS_RE.match(f.name)
            if m and m.group(1) not in bases_with_txt:
                skipped.append(SkippedFile(f, f"positions EXR without annotation {m.group(1)}.txt"))
        for txt in sorted(good, key=_scan_key):
            sf = scan_files(txt)
            entries.append(
                ScanEntry(
                    root=root,
                    scene=scene,
                    txt_path=txt,
                    positions_path=sf.positions,
                    intensity_path=sf.intensity_source(),
                    synthetic=synthetic,
                    order=len(entries),
                )
            )
    return Discovery(root=root, entries=entries, skipped=skipped, scenes=scenes)
