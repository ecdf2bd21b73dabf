"""Read one scan (points, validity, intensity, annotation) from disk or from arrays."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from binpose.errors import ScanFormatError
from binpose.scans.annotation import read_annotation
from binpose.scans.exr import read_positions_exr
from binpose.scans.images import read_intensity_png
from binpose.scans.paths import scan_files
from binpose.scans.types import Scan
from binpose.scans.validity import sanitize_positions

__all__ = ["read_scan", "scan_from_arrays"]


def _check_intensity(intensity: np.ndarray, xyz: np.ndarray, name: str | Path) -> np.ndarray:
    intensity = np.asarray(intensity)
    if intensity.shape != xyz.shape[:2]:
        raise ScanFormatError(
            name,
            f"intensity is {intensity.shape[1] if intensity.ndim > 1 else '?'}x"
            f"{intensity.shape[0]} but the positions are {xyz.shape[1]}x{xyz.shape[0]} "
            "(width x height); they must match",
        )
    return intensity


def read_scan(path: str | Path, z_range_mm: tuple[float, float] | None = None) -> Scan:
    """Read one scan of the bin dataset.

    Args:
        path: the annotation ``.../scan_NNN.txt`` (also ``scan_NNN_bad.txt`` and the like)
            or the positions EXR ``.../scan_NNN_positions.exr``. With an EXR path the
            annotation ``scan_NNN.txt`` is loaded when it exists.
        z_range_mm: the scanner's working range on Z (mm); points outside it, non-finite
            ones and ones at z <= 0 are dropped (:mod:`binpose.scans.validity`); None: the
            PhoXi range 458..2118 mm.

    Returns:
        A :class:`Scan`: ``xyz`` (H, W, 3) float32 camera frame mm (invalid = 0), ``valid``
        (H, W) bool (not (0, 0, 0), finite, in the working range), ``dropped``,
        ``intensity`` (H, W) float32 [0, 1]
        from ``scan_NNN_intensitymap.png`` or ``scan_NNN_colors.png`` (to gray) or None,
        ``T_cam_bin`` (4, 4) det-fixed and ``T_cam_bin_original``, ``corners`` (8, 3) or
        None, ``synthetic`` from the scene's flag file.

    Raises:
        ScanFormatError: naming the file and the problem (missing or bad EXR, bad
            annotation, intensity of another size, ...).
    """
    path = Path(path)
    files = scan_files(path)
    if path.suffix == ".txt" and not path.is_file():
        raise ScanFormatError(path, "annotation file not found")
    annotation = read_annotation(files.annotation) if files.annotation.is_file() else None
    xyz, valid, dropped = sanitize_positions(read_positions_exr(files.positions), z_range_mm)
    intensity_path = files.intensity_source()
    intensity = None
    if intensity_path is not None:
        intensity = _check_intensity(read_intensity_png(intensity_path), xyz, intensity_path)
    return Scan(
        path=files.annotation if annotation is not None else files.positions,
        xyz=xyz,
        valid=valid,
        intensity=intensity,
        T_cam_bin=None if annotation is None else annotation.T_cam_bin,
        T_cam_bin_original=None if annotation is None else annotation.T_cam_bin_original,
        corners=None if annotation is None else annotation.corners,
        synthetic=files.synthetic_flag.is_file(),
        det_fixed=False if annotation is None else annotation.det_fixed,
        positions_path=files.positions,
        intensity_path=intensity_path,
        dropped=dropped,
    )


def scan_from_arrays(
    xyz: np.ndarray,
    intensity: np.ndarray | None = None,
    path: str | Path | None = None,
    z_range_mm: tuple[float, float] | None = None,
) -> Scan:
    """A :class:`Scan` from in-memory arrays (uploads, simulators), without annotation.

    Validity is computed exactly as by :func:`read_scan`.

    Args:
        xyz: (H, W, 3) points, camera frame, mm; (0, 0, 0) = no measurement; non-finite,
            z <= 0 and outside the working range = dropped (counted in ``dropped``).
        intensity: (H, W) gray, float in [0, 1] or uint8, or None.
        path: a name for the scan (used in messages); ``"<memory>"`` when None.
        z_range_mm: the working range on Z (mm); None: the PhoXi range 458..2118 mm.

    Raises:
        ScanFormatError: wrong shapes, or intensity outside [0, 1].
    """
    name = Path(path) if path is not None else Path("<memory>")
    arr = np.asarray(xyz)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ScanFormatError(name, f"positions must be (H, W, 3), got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ScanFormatError(name, f"positions must be numeric, got dtype {arr.dtype}")
    xyz_clean, valid, dropped = sanitize_positions(arr, z_range_mm)
    gray = None
    if intensity is not None:
        gray = np.asarray(intensity)
        if gray.dtype == np.uint8:
            gray = gray.astype(np.float32) / np.float32(255.0)
        elif np.issubdtype(gray.dtype, np.floating):
            gray = gray.astype(np.float32)
            if not np.isfinite(gray).all() or gray.min(initial=0) < 0 or gray.max(initial=0) > 1:
                raise ScanFormatError(name, "intensity must be finite and within [0, 1]")
        else:
            raise ScanFormatError(name, f"intensity must be uint8 or float, got {gray.dtype}")
        gray = _check_intensity(gray, xyz_clean, name)
    return Scan(path=name, xyz=xyz_clean, valid=valid, intensity=gray, dropped=dropped)
