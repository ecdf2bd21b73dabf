"""The positions EXR: per-pixel X, Y, Z in the camera frame, millimetres.

OpenCV (with ``OPENCV_IO_ENABLE_OPENEXR``, see :func:`binpose._deps.import_cv2`) reads the
dataset's EXRs as (H, W, 3) float32 in the order [X, Y, Z] (its B, G, R slots) and writes
them back the same way, so reading and writing through OpenCV keeps the channel order of
the reference code. Invalid pixels are (0, 0, 0); NaN/inf are treated as invalid too.

Other scanner SDKs name the channels ``X``, ``Y``, ``Z``; OpenCV reads only R, G, B (an
X/Y/Z file comes back as one luminance channel, or not at all when it is half float; of a
multi-part file only the first part). So the header is looked at first (with OpenEXR, tens
of microseconds): a file whose first part has R, G, B channels is read the dataset's way,
through OpenCV; otherwise the first part with channels named ``X``, ``Y``, ``Z`` (any case;
or ``<layer>.X``, ``<layer>.Y``, ``<layer>.Z`` of one layer) is read with the OpenEXR
package; any other file goes to OpenCV, whose checks say what is wrong with it.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from binpose._deps import import_cv2
from binpose.errors import ScanFormatError
from binpose.io_utils import atomic_path
from binpose.scans.validity import sanitize_positions

__all__ = [
    "EXR_MAGIC",
    "decode_positions_exr",
    "decode_positions_exr_raw",
    "positions_to_valid",
    "read_positions_exr",
    "read_xyz_channels",
    "write_positions_exr",
]

EXR_MAGIC = b"\x76\x2f\x31\x01"
"""The first bytes of an OpenEXR file."""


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
        if raw is not None and not raw.startswith(EXR_MAGIC):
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


def _xyz_channel_names(names: list[str]) -> tuple[str, str, str] | None:
    """The names of the X, Y, Z channels among ``names`` (any case), or None.

    Bare ``X``, ``Y``, ``Z`` first; else ``<layer>.X``, ``<layer>.Y``, ``<layer>.Z`` when
    exactly one layer has all three.
    """
    lower = {n.lower(): n for n in names}
    if all(c in lower for c in "xyz"):
        return lower["x"], lower["y"], lower["z"]
    layers = {n.rpartition(".")[0] for n in lower if n.rpartition(".")[2] in ("x", "y", "z")}
    found = [
        layer for layer in sorted(layers) if layer and all(f"{layer}.{c}" in lower for c in "xyz")
    ]
    if len(found) != 1:
        return None
    x, y, z = (lower[f"{found[0]}.{c}"] for c in "xyz")
    return x, y, z


def _open_exr(source: Path | bytes, header_only: bool) -> Any:
    import OpenEXR

    target: Any = str(source) if isinstance(source, Path) else io.BytesIO(source)
    return OpenEXR.File(target, separate_channels=True, header_only=header_only)


def read_xyz_channels(
    source: Path | bytes,
    name: str | Path,
    check_size: Callable[[int, int], None] | None = None,
) -> np.ndarray | None:
    """Read an EXR's channels named X, Y, Z (any case) with the OpenEXR package.

    The header is read first to decide: a file whose first part has channels R, G and B is
    the dataset's (None: OpenCV reads it); otherwise the first part with X, Y, Z channels
    is read (module docstring).

    Args:
        source: the EXR's path, or its bytes (an upload).
        name: how to name the file in error messages.
        check_size: called with ``(width, height)`` from the header before any pixel memory
            is allocated; it may raise (the service's pixel limit).

    Returns:
        (H, W, 3) float32 ``[X, Y, Z]``, camera frame, mm, as stored (NaN kept; half floats
        widened); None when the file is an R, G, B one, OpenEXR cannot read its header, or
        no part has X, Y, Z channels (the caller then reads it with OpenCV, whose checks
        report what is wrong).

    Raises:
        ScanFormatError: X, Y, Z channels that are truncated, sub-sampled, of different
            sizes, empty or not floats.
    """
    import OpenEXR

    try:
        head = _open_exr(source, header_only=True)
        parts = [
            [c.name for c in head.header(i).get("channels", [])] for i in range(len(head.parts))
        ]
    except (RuntimeError, ValueError, OSError, OpenEXR.error):
        return None
    if not parts or {"R", "G", "B"} <= set(parts[0]):
        return None
    hits = [(i, xyz) for i, xyz in enumerate(map(_xyz_channel_names, parts)) if xyz is not None]
    if not hits:
        return None
    part, names = hits[0]
    lo, hi = head.header(part)["dataWindow"]
    if check_size is not None:
        check_size(int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1))
    try:
        channels = _open_exr(source, header_only=False).channels(part)
    except (RuntimeError, ValueError, OSError, OpenEXR.error) as exc:
        raise ScanFormatError(
            name, f"unreadable positions EXR (truncated or corrupt: {exc})"
        ) from None
    planes = []
    for n in names:
        ch = channels[n]
        if ch.xSampling != 1 or ch.ySampling != 1:
            raise ScanFormatError(
                name, f"positions EXR channel {n!r} is sub-sampled; X, Y, Z must be full size"
            )
        px = np.asarray(ch.pixels)
        if not np.issubdtype(px.dtype, np.floating):
            raise ScanFormatError(
                name, f"positions EXR must hold float32 values (mm), found {px.dtype} in {n!r}"
            )
        planes.append(px.astype(np.float32, copy=False))
    if len({p.shape for p in planes}) != 1:
        raise ScanFormatError(name, "positions EXR channels X, Y, Z differ in size")
    return _check_decoded(np.ascontiguousarray(np.stack(planes, axis=-1)), name, None)


def read_positions_exr(
    path: str | Path, check_size: Callable[[int, int], None] | None = None
) -> np.ndarray:
    """Read a positions EXR as written by the scanner (raw values, NaN kept).

    Args:
        path: ``scan_NNN_positions.exr``, or any EXR with R, G, B channels (the dataset's
            layout, through OpenCV) or channels named X, Y, Z (through OpenEXR).
        check_size: for the X, Y, Z path, called with ``(width, height)`` before the pixels
            are read; it may raise.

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
        xyz = read_xyz_channels(path, path, check_size) if head == EXR_MAGIC else None
        if xyz is not None:
            return xyz
        with quiet_opencv():
            img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except (cv2.error, OSError) as exc:
        raise ScanFormatError(path, f"unreadable positions EXR ({exc})") from None
    return _check_decoded(img, path, head)


def decode_positions_exr_raw(
    data: bytes,
    name: str = "positions",
    check_size: Callable[[int, int], None] | None = None,
) -> np.ndarray:
    """Decode an uploaded positions EXR held in memory, values as stored (NaN kept).

    R, G, B channels are decoded by OpenCV, channels named X, Y, Z by OpenEXR (module
    docstring).

    Args:
        data: the bytes of an EXR file.
        name: how to name the input in error messages.
        check_size: for the X, Y, Z path, called with ``(width, height)`` before the pixels
            are read; it may raise.

    Returns:
        (H, W, 3) float32, [X, Y, Z] in the camera frame, mm.

    Raises:
        ScanFormatError: as :func:`decode_positions_exr`.
    """
    if isinstance(data, (bytes, bytearray, memoryview)) and bytes(data[:4]) == EXR_MAGIC:
        xyz = read_xyz_channels(bytes(data), name, check_size)
        if xyz is not None:
            return xyz
    raw, img = decode_image_bytes(data, name, "positions EXR")
    return _check_decoded(img, name, raw)


def decode_positions_exr(data: bytes, name: str = "positions") -> tuple[np.ndarray, np.ndarray]:
    """Decode an uploaded positions EXR held in memory.

    ``cv2.imdecode`` handles R, G, B EXRs (OpenCV spools it to a temporary file internally);
    channels named X, Y, Z are read with OpenEXR (module docstring).

    Args:
        data: the bytes of an EXR file.
        name: how to name the input in error messages.

    Returns:
        ``(xyz, valid)`` as :func:`positions_to_valid`: (H, W, 3) float32 mm camera frame,
        invalid = 0; (H, W) bool.

    Raises:
        ScanFormatError: empty, not an EXR, truncated/corrupt, not 3 float channels.
    """
    return positions_to_valid(decode_positions_exr_raw(data, name))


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
