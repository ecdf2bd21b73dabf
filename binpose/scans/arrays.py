"""Scans saved as NumPy arrays: ``.npy`` and ``.npz`` files, read safely.

Accepted layouts (values float, converted to float32):

- ``.npy``: one array (H, W, 3) XYZ, camera frame, mm, (0, 0, 0) = no measurement; or
  (H, W, 4) XYZ + intensity in [0, 1];
- ``.npz``: one such array under any name, or ``xyz`` (H, W, 3) and ``intensity`` (H, W).

The arrays are read with numpy's own format reader, never unpickling
(``allow_pickle=False``), and each header is checked (dimensions, dtype, and the declared
size against the caller's ``check_size``) before any array memory is allocated, so a small
file cannot claim a huge array (a zip bomb or a lying header). The service and the CLI read
arrays through this one module.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from binpose.errors import ScanFormatError

__all__ = [
    "NPY_MAGIC",
    "NPZ_MAGICS",
    "SizeCheck",
    "decode_scan_array",
    "read_scan_array",
]

NPY_MAGIC = b"\x93NUMPY"
"""The first bytes of an ``.npy`` file."""

NPZ_MAGICS = (b"PK\x03\x04", b"PK\x05\x06")
"""The first bytes of an ``.npz`` (a zip archive; the second: an empty one)."""

SizeCheck = Callable[[int, int], None]
"""Called with a scan's ``(width, height)`` before its pixels are allocated; may raise."""

_READ_ERRORS = (ValueError, OSError, EOFError, zipfile.BadZipFile, RuntimeError)


def _read_header(fp: Any, name: str | Path, what: str) -> tuple[tuple[int, ...], np.dtype]:
    fmt = np.lib.format
    try:
        version = fmt.read_magic(fp)
        if version == (1, 0):
            shape, _, dtype = fmt.read_array_header_1_0(fp)
        elif version == (2, 0):
            shape, _, dtype = fmt.read_array_header_2_0(fp)
        else:
            raise ValueError(f"unsupported .npy format version {version}")
    except (ValueError, OSError, SyntaxError, EOFError) as exc:
        raise ScanFormatError(name, f"{what}unreadable .npy array ({exc})") from None
    return tuple(int(n) for n in shape), np.dtype(dtype)


def _check_header(
    shape: tuple[int, ...],
    dtype: np.dtype,
    name: str | Path,
    what: str,
    intensity: bool,
    check_size: SizeCheck | None,
) -> None:
    if dtype.hasobject or dtype.fields is not None:
        raise ScanFormatError(name, f"{what}object or structured arrays are not accepted ({dtype})")
    if not np.issubdtype(dtype, np.floating):
        raise ScanFormatError(name, f"{what}expected float32 values (mm), got dtype {dtype}")
    if intensity:
        if len(shape) != 2:
            raise ScanFormatError(name, f"{what}intensity must be (H, W), got shape {shape}")
    elif len(shape) != 3 or shape[2] not in (3, 4):
        raise ScanFormatError(
            name,
            f"{what}expected shape (H, W, 3) XYZ in mm or (H, W, 4) XYZ + intensity, got {shape}",
        )
    if check_size is not None:
        check_size(shape[1], shape[0])


def _read_array(
    open_fp: Callable[[], Any],
    name: str | Path,
    what: str,
    intensity: bool,
    check_size: SizeCheck | None,
) -> np.ndarray:
    """Check an .npy header, then read the array (never unpickling).

    ``open_fp`` returns a fresh file object at the array's start each time it is called:
    the header is read and checked first, so no memory is allocated for a bad one.
    ``what`` prefixes the messages (``"array 'xyz': "`` for an .npz member).
    """
    with open_fp() as fp:
        shape, dtype = _read_header(fp, name, what)
    _check_header(shape, dtype, name, what, intensity, check_size)
    try:
        with open_fp() as fp:
            return np.lib.format.read_array(fp, allow_pickle=False)
    except _READ_ERRORS as exc:
        raise ScanFormatError(
            name, f"{what}unreadable array data (truncated or corrupt: {exc})"
        ) from None


def _read_npz(
    data: bytes, name: str | Path, check_size: SizeCheck | None
) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
        names = [n for n in archive.namelist() if not n.endswith("/")]
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise ScanFormatError(name, f"unreadable .npz archive ({exc})") from None
    keys = {n.removesuffix(".npy"): n for n in names}
    with archive:
        if len(keys) == 1:
            (main,) = keys
            extra = None
        elif set(keys) == {"xyz", "intensity"}:
            main, extra = "xyz", "intensity"
        else:
            raise ScanFormatError(
                name,
                "an .npz scan holds one array (H, W, 3|4), or 'xyz' (H, W, 3) and "
                f"'intensity' (H, W); found {sorted(keys) or 'no arrays'}",
            )

        def member(key: str) -> Callable[[], Any]:
            return lambda: archive.open(keys[key])

        try:
            arr = _read_array(member(main), name, f"array {main!r}: ", False, check_size)
            gray = None
            if extra is not None:
                what = f"array {extra!r}: "
                gray = _read_array(member(extra), name, what, True, check_size)
        except (zipfile.BadZipFile, OSError, EOFError, RuntimeError, NotImplementedError) as exc:
            raise ScanFormatError(name, f"unreadable .npz member ({exc})") from None
    if extra is not None and arr.shape[2] != 3:
        raise ScanFormatError(
            name,
            f"with a separate 'intensity', 'xyz' must be (H, W, 3), got {arr.shape}",
        )
    return arr, gray


def decode_scan_array(
    data: bytes, name: str | Path = "<memory>", check_size: SizeCheck | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Parse the bytes of an ``.npy`` or ``.npz`` scan (module docstring for the layouts).

    Args:
        data: the file's bytes; the type is told by its first bytes (:data:`NPY_MAGIC`,
            :data:`NPZ_MAGICS`), not by a name.
        name: how to name the file in error messages.
        check_size: called with ``(width, height)`` from the header, before any pixel
            memory is allocated; it may raise (e.g. the service's pixel limit).

    Returns:
        ``(xyz, intensity)``: (H, W, 3) float32 points, camera frame, mm, as stored (NaN,
        zeros and impossible points kept: :func:`binpose.scans.scan_from_arrays` sorts them
        out), and (H, W) float32 intensity (not yet range-checked) or None.

    Raises:
        ScanFormatError: not an .npy/.npz, unreadable or truncated, object/structured or
            non-float arrays, wrong shapes, intensity of another size.
    """
    if data.startswith(NPY_MAGIC):
        arr = _read_array(lambda: io.BytesIO(data), name, "", False, check_size)
        gray = None
    elif data.startswith(NPZ_MAGICS):
        arr, gray = _read_npz(data, name, check_size)
    else:
        raise ScanFormatError(name, "not a NumPy .npy or .npz file (no NumPy or zip magic)")
    arr = arr.astype(np.float32, copy=False)
    xyz = arr
    if arr.shape[2] == 4:
        xyz, gray = arr[..., :3], arr[..., 3]
    if gray is not None:
        gray = np.asarray(gray).astype(np.float32, copy=False)
        if gray.shape != xyz.shape[:2]:
            raise ScanFormatError(
                name,
                f"intensity is {gray.shape[1]}x{gray.shape[0]} but the positions are "
                f"{xyz.shape[1]}x{xyz.shape[0]} (width x height)",
            )
    return xyz, gray


def read_scan_array(
    path: str | Path, check_size: SizeCheck | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Read an ``.npy`` / ``.npz`` scan file: :func:`decode_scan_array` of its bytes.

    Returns:
        ``(xyz, intensity)``: (H, W, 3) float32 camera frame mm as stored; (H, W) or None.

    Raises:
        ScanFormatError: the file is missing or unreadable, or as :func:`decode_scan_array`.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScanFormatError(path, f"cannot read the file ({exc.strerror or exc})") from None
    return decode_scan_array(data, path, check_size)
