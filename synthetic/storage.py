"""On-disk layout of a generated dataset, and its readers and writers.

::

    DIR/
      dataset.json          settings, split sizes, ζ, hole check, status (the manifest)
      train.csv val.csv test.csv
                            one row per image: id,r11,r12,r13,r21,r22,r23,r31,r32,r33
                            (the object -> world rotation, row-major, %.17g: exact float64)
      train/000000.png ...  the images, RGB PNG, named by id (6 digits)
      val/ test/
      distribution.png      R·(1, 0, 0) on the sphere, one colour per split
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from binpose.errors import BinposeError
from binpose.io_utils import atomic_write, atomic_write_text
from binpose.jsontypes import JsonDict

__all__ = [
    "LABEL_COLUMNS",
    "MANIFEST",
    "DatasetFormatError",
    "image_path",
    "png_is_valid",
    "read_labels",
    "read_manifest",
    "read_settings",
    "write_labels",
    "write_manifest",
]

MANIFEST = "dataset.json"
LABEL_COLUMNS = ("id", "r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class DatasetFormatError(BinposeError):
    """A dataset folder or file that cannot be used; the message names the file."""


def image_path(root: str | Path, split: str, index: int) -> Path:
    """``root/split/NNNNNN.png``, the image of sample ``index`` of ``split``."""
    return Path(root) / split / f"{int(index):06d}.png"


def write_labels(path: str | Path, rotations: np.ndarray) -> Path:
    """Write one split's labels (atomically).

    Args:
        path: the CSV to write.
        rotations: (N, 3, 3) object -> world rotations; row i gets id i.

    Returns:
        ``path``.
    """
    R = np.asarray(rotations, dtype=np.float64).reshape(-1, 9)
    with atomic_write(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(LABEL_COLUMNS)
        for i, row in enumerate(R):
            w.writerow([i, *(f"{x:.17g}" for x in row)])
    return Path(path)


def read_labels(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read one split's labels.

    Args:
        path: a CSV written by :func:`write_labels`.

    Returns:
        (N,) int64 ids and (N, 3, 3) float64 rotations.

    Raises:
        DatasetFormatError: naming the file, for a missing file, a wrong header, a
            malformed row or a matrix that is not a rotation.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetFormatError(f"{path}: label file not found")
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows or tuple(rows[0]) != LABEL_COLUMNS:
        raise DatasetFormatError(f"{path}: header must be {','.join(LABEL_COLUMNS)}")
    ids, mats = [], []
    for n, row in enumerate(rows[1:], start=2):
        try:
            if len(row) != len(LABEL_COLUMNS):
                raise ValueError(f"{len(row)} fields, expected {len(LABEL_COLUMNS)}")
            ids.append(int(row[0]))
            mats.append([float(x) for x in row[1:]])
        except ValueError as exc:
            raise DatasetFormatError(f"{path}: line {n}: {exc}") from None
    R = np.asarray(mats, dtype=np.float64).reshape(-1, 3, 3)
    if len(R):
        err = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2))
        bad = np.flatnonzero((err > 1e-6) | (np.linalg.det(R) < 0))
        if len(bad):
            raise DatasetFormatError(
                f"{path}: line {bad[0] + 2}: the 9 numbers are not a rotation matrix"
            )
    return np.asarray(ids, dtype=np.int64), R


def png_is_valid(path: str | Path, width: int, height: int) -> bool:
    """Whether ``path`` is a complete PNG of the given size (header and end chunk read).

    Cheap enough for resuming 11,000 images: reads 24 bytes at the start (signature,
    IHDR width and height) and 12 at the end (the IEND chunk).
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(24)
            fh.seek(-12, 2)
            tail = fh.read(12)
    except OSError:
        return False
    if len(head) < 24 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        return False
    w, h = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    return (w, h) == (width, height) and tail[4:8] == b"IEND"


def read_manifest(root: str | Path) -> JsonDict:
    """The dataset's ``dataset.json``.

    Raises:
        DatasetFormatError: if it is missing or not valid JSON.
    """
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise DatasetFormatError(
            f"{path}: not found; is {root} a dataset made by `python -m synthetic generate`?"
        )
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DatasetFormatError(f"{path}: not valid JSON ({exc})") from None


#: Settings a manifest may lack, with the value that its dataset was made with: datasets
#: written before palettes existed have binpose's first colours.
SETTINGS_BEFORE_THEY_WERE_RECORDED = {"palette": "random-hue"}


def read_settings(root: str | Path) -> JsonDict:
    """The generator settings the dataset was made with (``dataset.json``'s ``settings``),
    with :data:`SETTINGS_BEFORE_THEY_WERE_RECORDED` filled in where a manifest lacks them.

    Raises:
        DatasetFormatError: if the manifest is missing or not valid JSON.
    """
    return {**SETTINGS_BEFORE_THEY_WERE_RECORDED, **read_manifest(root).get("settings", {})}


def write_manifest(root: str | Path, manifest: JsonDict) -> Path:
    """Write ``dataset.json`` atomically."""
    path = Path(root) / MANIFEST
    atomic_write_text(path, json.dumps(manifest, indent=2, sort_keys=False) + "\n")
    return path
