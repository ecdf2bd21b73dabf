"""The scan files named by command-line arguments (files as given, folders searched)."""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path

from binpose.errors import ScanFormatError
from binpose.scans.formats._common import ANNOTATION_RE, POSITIONS_RE

__all__ = ["SCAN_SUFFIXES", "collect_scan_paths"]

SCAN_SUFFIXES = (".txt", ".exr", ".npy", ".npz", ".pcd", ".ply")
"""The file name endings of scans (any case); others are recognised by their content."""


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
            m = POSITIONS_RE.match(f)
            if ANNOTATION_RE.match(f) or suffix in (".npy", ".npz", ".pcd", ".ply"):
                found.append(Path(folder) / f)
            elif m is not None:
                if f"{m.group(1)}.txt" not in names:
                    found.append(Path(folder) / f)
            elif suffix == ".exr" and not lower.endswith("_normals.exr"):
                found.append(Path(folder) / f)
    return sorted(found, key=lambda p: _natural_key(p.relative_to(root)))


def _scan_key(path: Path) -> tuple[Path, str]:
    """The same key for a dataset scan's annotation and positions EXR."""
    m = ANNOTATION_RE.match(path.name) or POSITIONS_RE.match(path.name)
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
