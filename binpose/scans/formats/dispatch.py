"""One reader for every scan format: :func:`read_any_scan` (a file) and
:func:`decode_any_scan` (an upload's bytes) dispatch on the name or the first bytes."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from binpose.errors import ScanFormatError
from binpose.scans.arrays import SizeCheck, decode_scan_array
from binpose.scans.exr import decode_positions_exr_raw, read_positions_exr
from binpose.scans.formats._common import POSITIONS_RE, Size, scan_kind
from binpose.scans.formats.pcd import read_pcd
from binpose.scans.formats.ply import read_ply
from binpose.scans.images import read_intensity_png
from binpose.scans.reader import read_scan, scan_from_arrays
from binpose.scans.types import Scan

__all__ = ["decode_any_scan", "intensity_beside", "read_any_scan"]

_KIND_OF_SUFFIX = {".exr": "exr", ".npy": "npy", ".npz": "npz", ".pcd": "pcd", ".ply": "ply"}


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
    if suffix == ".txt" or POSITIONS_RE.match(path.name):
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
