"""The in-memory form of one structured scan and its annotation."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from binpose.scans.validity import DroppedPixels

__all__ = ["Scan"]


@dataclass
class Scan:
    """One structured scan of the bin dataset, with its annotation when there is one.

    Frames and units: ``xyz`` holds, per pixel, the measured point in the **camera frame in
    millimetres**; ``T_cam_bin`` maps bin-model coordinates (mm) to camera coordinates (mm).

    Attributes:
        path: the annotation file ``scan_NNN.txt`` (or the positions EXR when the scan has
            no annotation).
        xyz: (H, W, 3) float32, camera frame, mm; invalid pixels are exactly 0.
        valid: (H, W) bool, True where the scanner measured a finite, non-zero point.
        intensity: (H, W) float32 gray scale in [0, 1], or None when no texture exists.
        T_cam_bin: (4, 4) float64 annotation after the det fix (proper rotation), or None.
        T_cam_bin_original: (4, 4) float64 annotation as written in the file, or None.
        corners: (8, 3) float64 bounding-box corners in the camera frame (mm), or None.
        synthetic: True when the scene folder holds the ``synthetic`` flag file.
        det_fixed: True when the annotation was left-handed and its y column was negated.
        positions_path: the positions EXR the points came from.
        intensity_path: the PNG the intensity came from, or None.
        dropped: pixels dropped as physically impossible (non-finite, z <= 0, outside
            the working range), by reason; None when the scan was built without the check.
    """

    path: Path
    xyz: np.ndarray
    valid: np.ndarray
    intensity: np.ndarray | None = None
    T_cam_bin: np.ndarray | None = None
    T_cam_bin_original: np.ndarray | None = None
    corners: np.ndarray | None = None
    synthetic: bool = False
    det_fixed: bool = False
    positions_path: Path | None = None
    intensity_path: Path | None = None
    dropped: DroppedPixels | None = None

    @property
    def height(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def width(self) -> int:
        return int(self.xyz.shape[1])

    @property
    def valid_fraction(self) -> float:
        """Share of pixels with a measurement, in [0, 1]."""
        return float(self.valid.mean()) if self.valid.size else 0.0

    @property
    def scene_dir(self) -> Path:
        return Path(self.path).parent
