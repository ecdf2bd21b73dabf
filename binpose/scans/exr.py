"""The positions EXR: per-pixel X, Y, Z in the camera frame, millimetres.

OpenCV (with ``OPENCV_IO_ENABLE_OPENEXR``, see :func:`binpose._deps.import_cv2`) reads the
dataset's EXRs as (H, W, 3) float32 in the order [X, Y, Z] (its B, G, R slots) and writes
them back the same way, so reading and writing through OpenCV keeps the channel order of
the reference code. Invalid pixels are (0, 0, 0); NaN/inf are treated as invalid too.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from binpose._deps import import_cv2
from binpose.errors import ScanFormatError
from binpose.io_utils import atomic_path
from binpose.scans.validity import sanitize_positions

__all__ = [
    "decode_positions_exr",
    "decode_positions_exr_raw",
    "positions_to_valid",
    "read_positions_exr",
    "write_positions_exr",
]

_EXR_MAGIC = b"\x76\x2f\x31\x01"


@contextlib.contextmanager
def quiet_opencv() -> Iterator[None]:
    """Silence OpenCV's own stderr logging while we turn its failures into clear errors."""
    cv2 = import_cv2()
    logging = getattr(getattr(cv2, "utils", None), "logging", None)
    if logging is None:  # pragma: no cover - very old OpenCV
        yield
        return
    previous = logging.getLogLevel()
    logging.setLogLevel(logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        logging.setLogLevel(previous)


def decode_image_bytes(data: object, name: str, what: str) -> tuple[bytes, np.ndarray | None]:
    """Decode an uploaded image file's bytes with OpenCV, unchanged (any depth/channels).

    Args:
        data: the file's bytes (bytes, bytearray or memoryview).
        name: the upload's name for error messages (e.g. the form field).
        what: what the file should be, for error messages (e.g. "positions EXR").

    Returns:
        ``(raw, img)``: the bytes and OpenCV's array (None when OpenCV could not decode).

    Raises:
        ScanFormatError: not bytes, empty, or OpenCV raised while decoding.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ScanFormatError(name, f"expected the {what} file's bytes, got {type(data).__name__}")
    raw = bytes(data)
    if not raw:
        raise ScanFormatError(name, "empty upload (0 bytes)")
    cv2 = import_cv2()
    try:
        with quiet_opencv():
            img = cv2.imdecode(np.frombuffer(raw, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise ScanFormatError(name, f"unreadable {what} ({exc})") from None
    return raw, img


def positions_to_valid(
    xyz: np.ndarray, z_range_mm: tuple[float, float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Clean a positions image and compute its validity mask.

    Args:
        xyz: (H, W, 3) points, camera frame, mm.
        z_range_mm: the scanner's working range on Z (mm); None: the PhoXi range
            (:data:`binpose.scans.validity.WORKING_RANGE_MM`).

    Returns:
        ``(xyz, valid)``: (H, W, 3) float32 with every invalid pixel set to exactly 0, and
        (H, W) bool that is True where all three values are finite, not all zero, and the
        point lies in front of the camera within the working range (see
        :func:`binpose.scans.validity.sanitize_positions`, which also counts the dropped).
    """
    xyz_clean, valid, _ = sanitize_positions(xyz, z_range_mm)
    return xyz_clean, valid


def _check_decoded(img: np.ndarray | None, name: str | Path, raw: bytes | None) -> np.ndarray:
    if img is None:
        if raw is not None and not raw.startswith(_EXR_MAGIC):
            raise ScanFormatError(name, "not an OpenEXR file (missing EXR magic number)")
        raise ScanFormatError(name, "unreadable positions EXR (truncated or corrupt)")
    if img.ndim == 2 or (img.ndim == 3 and img.shape[2] != 3):
        channels = 1 if img.ndim == 2 else img.shape[2]
        raise ScanFormatError(
            name, f"positions EXR must have 3 channels (X, Y, Z), found {channels}"
        )
    if img.dtype == np.float16:
        img = img.astype(np.float32)
    if img.dtype != np.float32:
        raise ScanFormatError(
            name, f"positions EXR must hold float32 values (mm), found {img.dtype}"
        )
    if img.shape[0] == 0 or img.shape[1] == 0:
        raise ScanFormatError(name, f"positions EXR is empty ({img.shape[1]}x{img.shape[0]})")
    return img


def read_positions_exr(path: str | Path) -> np.ndarray:
    """Read a positions EXR as written by the scanner (raw values, NaN kept).

    Args:
        path: ``scan_NNN_positions.exr``.

    Returns:
        (H, W, 3) float32, [X, Y, Z] in the camera frame, mm.

    Raises:
        ScanFormatError: missing, unreadable/truncated/corrupt, not 3 channels, not float.
    """
    path = Path(path)
    if not path.is_file():
        raise ScanFormatError(path, "positions EXR not found")
    cv2 = import_cv2()
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
        with quiet_opencv():
            img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except (cv2.error, OSError) as exc:
        raise ScanFormatError(path, f"unreadable positions EXR ({exc})") from None
    return _check_decoded(img, path, head)


def decode_positions_exr_raw(data: bytes, name: str = "positions") -> np.ndarray:
    """Decode an uploaded positions EXR held in memory, values as stored (NaN kept).

    Returns:
        (H, W, 3) float32, [X, Y, Z] in the camera frame, mm.

    Raises:
        ScanFormatError: as :func:`decode_positions_exr`.
    """
    raw, img = decode_image_bytes(data, name, "positions EXR")
    return _check_decoded(img, name, raw)


def decode_positions_exr(data: bytes, name: str = "positions") -> tuple[np.ndarray, np.ndarray]:
    """Decode an uploaded positions EXR held in memory.

    ``cv2.imdecode`` handles EXR (OpenCV spools it to a temporary file internally).

    Args:
        data: the bytes of an EXR file.
        name: how to name the input in error messages.

    Returns:
        ``(xyz, valid)`` as :func:`positions_to_valid`: (H, W, 3) float32 mm camera frame,
        invalid = 0; (H, W) bool.

    Raises:
        ScanFormatError: empty, not an EXR, truncated/corrupt, not 3 float channels.
    """
    raw, img = decode_image_bytes(data, name, "positions EXR")
    img = _check_decoded(img, name, raw)
    return positions_to_valid(img)


def write_positions_exr(path: str | Path, xyz: np.ndarray) -> Path:
    """Write a positions EXR atomically: 3 float32 channels, invalid pixels (0, 0, 0).

    Args:
        path: target ``scan_NNN_positions.exr``.
        xyz: (H, W, 3) points, camera frame, mm; non-finite values are written as 0.

    Returns:
        ``path``.
    """
    xyz = np.asarray(xyz)
    if xyz.ndim != 3 or xyz.shape[2] != 3:
        raise ValueError(f"positions must be (H, W, 3), got shape {xyz.shape}")
    xyz = np.ascontiguousarray(xyz, dtype=np.float32)
    xyz = np.where(np.isfinite(xyz).all(axis=2, keepdims=True), xyz, np.float32(0.0))
    cv2 = import_cv2()
    path = Path(path)
    with atomic_path(path) as tmp:
        ok = cv2.imwrite(str(tmp), xyz, [cv2.IMWRITE_EXR_TYPE, cv2.IMWRITE_EXR_TYPE_FLOAT])
        if not ok:
            raise ScanFormatError(path, "OpenCV could not write the EXR")
    return path
