"""The dataset index JSON, compatible with the reference code's ``dataset.json``.

The file is a flat JSON list of entries, as the reference ``generate_dataset`` wrote it,
with the reference fields ``dir``, ``exr_normals_path``, ``exr_positions_path``,
``txt_path``, ``corners`` (8x3 list, or ``[]``), ``orig_transform`` and
``proper_transform`` (4x4 lists, row-major, i.e. already transposed from the text), plus
``intensity_path`` (or null), ``synthetic`` and ``split``. Paths are relative to the
folder holding the index, with ``/`` separators, like the reference's paths relative to
the root where it kept ``dataset.json``; so an index saved in a root works with the
reference loader, and binpose resolves them against the index's folder wherever it is.

Entries are in split order: the training roots' entries (train and val interleaved in
root order), then the test roots'.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from binpose.errors import DataRootError, ScanFormatError
from binpose.io_utils import atomic_write_text
from binpose.jsontypes import JsonDict
from binpose.scans.annotation import read_annotation
from binpose.scans.discovery import ScanEntry
from binpose.scans.paths import scan_files
from binpose.scans.splits import SPLITS, Splits

__all__ = ["INDEX_FIELDS", "build_index", "read_index", "write_index"]

INDEX_FIELDS = (
    "dir",
    "exr_positions_path",
    "txt_path",
    "corners",
    "orig_transform",
    "proper_transform",
    "intensity_path",
    "synthetic",
    "split",
)


def _rel(path: Path, base: Path) -> str:
    try:
        rel = os.path.relpath(Path(path).resolve(), base.resolve())
    except ValueError:  # another drive (Windows)
        rel = str(Path(path).resolve())
    return Path(rel).as_posix()


def build_index(splits: Splits, index_dir: str | Path) -> list[JsonDict]:
    """The index entries (JSON-able dicts) with paths relative to ``index_dir``.

    Raises:
        ScanFormatError: an annotation that cannot be parsed, or a missing positions EXR
            (run ``binpose data check`` for the full list).
    """
    base = Path(index_dir)
    out = []
    for e in splits.entries():
        ann = read_annotation(e.txt_path)
        if not e.positions_path.is_file():
            raise ScanFormatError(e.positions_path, "positions EXR not found")
        sf = scan_files(e.txt_path)
        out.append(
            {
                "dir": _rel(e.scene_dir, base),
                "exr_normals_path": _rel(sf.normals, base),
                "exr_positions_path": _rel(e.positions_path, base),
                "txt_path": _rel(e.txt_path, base),
                "corners": [] if ann.corners is None else ann.corners.tolist(),
                "orig_transform": ann.T_cam_bin_original.tolist(),
                "proper_transform": ann.T_cam_bin.tolist(),
                "intensity_path": None
                if e.intensity_path is None
                else _rel(e.intensity_path, base),
                "synthetic": bool(e.synthetic),
                "split": e.split,
            }
        )
    return out


def write_index(path: str | Path, splits: Splits) -> Path:
    """Write the index JSON for ``splits`` atomically; returns ``path``."""
    path = Path(path)
    entries = build_index(splits, path.parent if str(path.parent) else Path("."))
    body = ",\n".join(" " + json.dumps(e) for e in entries)  # one entry per line
    atomic_write_text(path, "[\n" + body + ("\n" if entries else "") + "]\n")
    return path


def read_index(path: str | Path) -> list[ScanEntry]:
    """Read an index JSON (binpose's or the reference's ``dataset.json``).

    Args:
        path: the index file; relative paths in it are resolved against its folder.

    Returns:
        :class:`ScanEntry` objects in file order; ``split`` is None for entries without one
        (the reference's files); ``order`` is the position in the file.

    Raises:
        DataRootError: a missing file, invalid JSON, or entries without the needed fields.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataRootError(f"{path}: index file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataRootError(f"{path}: not a readable index JSON ({exc})") from None
    if not isinstance(data, list):
        raise DataRootError(f"{path}: an index must be a JSON list of entries")
    base = path.parent
    entries = []
    for i, item in enumerate(data):
        if not isinstance(item, dict) or "txt_path" not in item:
            raise DataRootError(f"{path}: entry {i} has no 'txt_path'")
        split = item.get("split")
        if split is not None and split not in SPLITS:
            raise DataRootError(f"{path}: entry {i} has unknown split {split!r}")
        txt = base / Path(str(item["txt_path"]).replace("\\", "/"))
        sf = scan_files(txt)
        positions = item.get("exr_positions_path")
        positions = base / Path(positions.replace("\\", "/")) if positions else sf.positions
        intensity = item.get("intensity_path")
        entries.append(
            ScanEntry(
                root=base,
                scene=str(item.get("dir", txt.parent.name)),
                txt_path=txt,
                positions_path=positions,
                intensity_path=None
                if not intensity
                else base / Path(str(intensity).replace("\\", "/")),
                synthetic=bool(item["synthetic"])
                if "synthetic" in item
                else sf.synthetic_flag.is_file(),
                order=i,
                split=split,
            )
        )
    return entries
