"""Write scans, annotations and predictions in exactly the bin dataset's format.

Every file goes through :mod:`binpose.io_utils` (temp file + rename), so a crash never
leaves a half-written scan that a reader would mistake for a real one. The writer is what
the scanner simulator (``data_tools``) and the tests use; see :mod:`binpose.scans.paths`
for the file names.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from binpose.errors import ScanFormatError
from binpose.io_utils import atomic_write_text
from binpose.scans.annotation import format_annotation, format_transform_line
from binpose.scans.exr import write_positions_exr
from binpose.scans.images import intensity_to_uint8, write_colors_png, write_intensity_png
from binpose.scans.paths import SYNTHETIC_FLAG, scan_files, scan_name

__all__ = ["mark_synthetic", "write_prediction", "write_scan"]


def _check_transform(T: np.ndarray, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{what} must be (4, 4), got {T.shape}")
    if not np.isfinite(T).all():
        raise ValueError(f"{what} must be finite")
    if not np.allclose(T[3], (0, 0, 0, 1)):
        raise ValueError(f"{what} bottom row must be (0, 0, 0, 1), got {T[3].tolist()}")
    return T


def mark_synthetic(scene_dir: str | Path) -> Path:
    """Create the empty ``synthetic`` flag file in a scene folder; returns its path."""
    flag = Path(scene_dir) / SYNTHETIC_FLAG
    atomic_write_text(flag, "")
    return flag


def write_scan(
    scene_dir: str | Path,
    index: int,
    xyz: np.ndarray,
    intensity: np.ndarray | None = None,
    T_cam_bin: np.ndarray | None = None,
    corners: np.ndarray | None = None,
    *,
    synthetic: bool = False,
    suffix: str = "",
) -> Path:
    """Write one scan's files into ``scene_dir``.

    Writes ``scan_NNN_positions.exr`` (3 float32 channels [X, Y, Z] as OpenCV reads them,
    invalid = (0, 0, 0)); the texture as ``scan_NNN_intensitymap.png`` (8-bit gray, real)
    or ``scan_NNN_colors.png`` (8-bit RGB, synthetic); and, when ``T_cam_bin`` is given,
    the annotation ``scan_NNN{suffix}.txt``. ``synthetic=True`` also marks the scene
    folder with the ``synthetic`` flag file.

    Args:
        scene_dir: the scene folder (created when missing).
        index: the scan number NNN (>= 0).
        xyz: (H, W, 3) points, camera frame, mm; NaN/inf are written as invalid (0).
        intensity: (H, W) gray or (H, W, 3) RGB, uint8 or float in [0, 1], or None.
        T_cam_bin: (4, 4) bin model -> camera transform (mm), or None for no annotation.
        corners: (8, 3) bounding-box corners in the camera frame (mm), or None.
        synthetic: write the synthetic flavour (colors PNG + scene flag).
        suffix: annotation name suffix, e.g. ``"_bad"`` for an annotation marked failed.

    Returns:
        The annotation path, or the positions EXR path when ``T_cam_bin`` is None.

    Raises:
        ValueError: on arrays of the wrong shape or dtype, or an unusable suffix.
    """
    scene_dir = Path(scene_dir)
    base = scan_name(index)
    if not isinstance(suffix, str) or any(c in suffix for c in "/\\.") or suffix.strip() != suffix:
        raise ValueError(f"suffix must be a plain name part such as '_bad', got {suffix!r}")
    xyz = np.asarray(xyz)
    if xyz.ndim != 3 or xyz.shape[2] != 3 or 0 in xyz.shape:
        raise ValueError(f"xyz must be (H, W, 3) with H, W > 0, got {xyz.shape}")
    if intensity is not None and np.asarray(intensity).shape[:2] != xyz.shape[:2]:
        raise ValueError(
            f"intensity shape {np.asarray(intensity).shape} does not match xyz {xyz.shape}"
        )
    T = None if T_cam_bin is None else _check_transform(T_cam_bin, "T_cam_bin")
    # Validate everything before the first file is written: no partial scans on bad input.
    texture = None if intensity is None else intensity_to_uint8(intensity)
    if texture is not None and not (
        texture.ndim == 2 or (texture.ndim == 3 and texture.shape[2] == 3)
    ):
        raise ValueError(f"intensity must be (H, W) gray or (H, W, 3) RGB, got {texture.shape}")
    text = None if T is None else format_annotation(T, corners)
    files = scan_files(scene_dir / f"{base}{suffix}.txt")
    scene_dir.mkdir(parents=True, exist_ok=True)
    if synthetic:
        mark_synthetic(scene_dir)
    write_positions_exr(files.positions, xyz)
    if texture is not None:
        if synthetic:
            write_colors_png(files.colors, texture)
        else:
            write_intensity_png(files.intensitymap, texture)
    if text is None:
        return files.positions
    atomic_write_text(files.annotation, text)
    return files.annotation


def write_prediction(
    scan_path: str | Path, T_cam_bin: np.ndarray, out_dir: str | Path | None = None
) -> Path:
    """Write ``prediction_scan_NNN.txt`` (same 16-number column-major line as annotations).

    Args:
        scan_path: the scan's file: the annotation ``scan_NNN.txt`` or positions EXR (the
            prediction is ``prediction_scan_NNN.txt``), or any other scan file
            (``prediction_<file name>.txt``, e.g. ``prediction_frame.ply.txt``).
        T_cam_bin: (4, 4) predicted bin -> camera transform, mm.
        out_dir: None writes beside the scan; a folder writes to
            ``out_dir/<scan's folder name>/`` instead (nothing beside the scan).

    Returns:
        The prediction file's path.
    """
    T = _check_transform(T_cam_bin, "T_cam_bin")
    scan_path = Path(scan_path)
    try:
        target = scan_files(scan_path).prediction
    except ScanFormatError:  # not named as in the dataset: the whole name (a.ply != a.pcd)
        target = scan_path.with_name(f"prediction_{scan_path.name}.txt")
    if out_dir is not None:
        target = Path(out_dir) / scan_path.parent.name / target.name
        target.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(target, format_transform_line(T) + "\n")
    return target
