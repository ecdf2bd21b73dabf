"""Intensity textures: ``scan_NNN_intensitymap.png`` (real, 8-bit gray) and
``scan_NNN_colors.png`` (synthetic, 8-bit RGB, converted to gray on reading)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from binpose._deps import import_cv2
from binpose.errors import ScanFormatError
from binpose.io_utils import atomic_path
from binpose.scans.exr import decode_image_bytes, quiet_opencv

__all__ = [
    "decode_intensity_png",
    "intensity_to_uint8",
    "intensity_to_unit",
    "read_intensity_png",
    "write_colors_png",
    "write_intensity_png",
]


def _image_to_gray(img: np.ndarray | None, name: str | Path) -> np.ndarray:
    """OpenCV image (gray, BGR or BGRA; 8 or 16 bit) -> (H, W) float32 in [0, 1]."""
    cv2 = import_cv2()
    if img is None:
        raise ScanFormatError(name, "unreadable intensity image (truncated or not an image)")
    if img.ndim == 3:
        if img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        elif img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
        elif img.shape[2] == 1:
            img = img[..., 0]
        else:
            raise ScanFormatError(name, f"intensity image has {img.shape[2]} channels")
    if img.dtype in (np.uint8, np.uint16):
        return intensity_to_unit(img)
    raise ScanFormatError(name, f"intensity image must be 8- or 16-bit, found {img.dtype}")


def intensity_to_unit(values: np.ndarray) -> np.ndarray:
    """Intensity values as float32 in [0, 1] (images, point-cloud fields).

    Args:
        values: (...) any numeric dtype: uint8 (/ 255), uint16 (/ 65535), else floats
            (non-finite and negative -> 0; divided by the largest when it exceeds 1).

    Returns:
        float32, same shape.
    """
    v = np.asarray(values)
    if v.dtype == np.uint8:
        return v.astype(np.float32) / np.float32(255.0)
    if v.dtype == np.uint16:
        return v.astype(np.float32) / np.float32(65535.0)
    f = v.astype(np.float32)
    f = np.where(np.isfinite(f) & (f > 0), f, np.float32(0.0))
    top = float(f.max(initial=0.0))
    return f / np.float32(top) if top > 1.0 else f


def read_intensity_png(path: str | Path) -> np.ndarray:
    """Read an intensity (gray) or colors (RGB) PNG as gray.

    Args:
        path: ``scan_NNN_intensitymap.png`` or ``scan_NNN_colors.png``.

    Returns:
        (H, W) float32 in [0, 1] (8-bit values / 255; colors via OpenCV's BGR2GRAY weights).
    """
    path = Path(path)
    if not path.is_file():
        raise ScanFormatError(path, "intensity image not found")
    cv2 = import_cv2()
    try:
        with quiet_opencv():
            img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise ScanFormatError(path, f"unreadable intensity image ({exc})") from None
    return _image_to_gray(img, path)


def decode_intensity_png(data: bytes, name: str = "intensity") -> np.ndarray:
    """Decode an uploaded intensity PNG held in memory.

    Returns:
        (H, W) float32 in [0, 1].

    Raises:
        ScanFormatError: empty or not a decodable 8/16-bit image.
    """
    _, img = decode_image_bytes(data, name, "intensity image")
    return _image_to_gray(img, name)


def intensity_to_uint8(intensity: np.ndarray) -> np.ndarray:
    """(H, W) or (H, W, 3) intensity as uint8: uint8 passes, floats in [0, 1] scale by 255.

    Raises:
        ValueError: float values outside [0, 1] or non-finite, or another dtype.
    """
    a = np.asarray(intensity)
    if a.dtype == np.uint8:
        return a
    if np.issubdtype(a.dtype, np.floating):
        if not np.isfinite(a).all() or a.min(initial=0.0) < 0.0 or a.max(initial=0.0) > 1.0:
            raise ValueError("float intensity must be finite and within [0, 1]")
        return np.rint(a * 255.0).astype(np.uint8)
    raise ValueError(f"intensity must be uint8 or float in [0, 1], got {a.dtype}")


def _write_png(path: Path, img: np.ndarray) -> Path:
    cv2 = import_cv2()
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise ScanFormatError(path, "OpenCV could not write the PNG")
    return path


def write_intensity_png(path: str | Path, intensity: np.ndarray) -> Path:
    """Write an 8-bit gray PNG atomically.

    Args:
        path: target ``scan_NNN_intensitymap.png``.
        intensity: (H, W) gray (uint8, or float in [0, 1]); (H, W, 3) RGB is converted to gray.
    """
    img = intensity_to_uint8(intensity)
    if img.ndim == 3 and img.shape[2] == 3:
        img = import_cv2().cvtColor(img, import_cv2().COLOR_RGB2GRAY)
    if img.ndim != 2:
        raise ValueError(f"intensity must be (H, W) or (H, W, 3), got {img.shape}")
    return _write_png(Path(path), np.ascontiguousarray(img))


def write_colors_png(path: str | Path, colors: np.ndarray) -> Path:
    """Write an 8-bit RGB PNG atomically (the synthetic scans' texture).

    Args:
        path: target ``scan_NNN_colors.png``.
        colors: (H, W, 3) RGB or (H, W) gray (replicated), uint8 or float in [0, 1].
    """
    img = intensity_to_uint8(colors)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"colors must be (H, W, 3) or (H, W), got {img.shape}")
    bgr = np.ascontiguousarray(img[..., ::-1])  # OpenCV stores B, G, R
    return _write_png(Path(path), bgr)
