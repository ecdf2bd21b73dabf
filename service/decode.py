"""Uploaded files -> :class:`~binpose.scans.Scan`, with a clear 4xx for every bad input.

The decoding itself is binpose's (:func:`binpose.scans.decode_positions_exr`,
:func:`~binpose.scans.decode_intensity_png`, :func:`~binpose.scans.scan_from_arrays`);
this module only picks the status code and names the form field:

- a file that is not of its field's type at all (checked by its magic number) -> **415**;
- a file of the right type that cannot be used (truncated, wrong channel count or dtype,
  wrong shape, intensity of another size, too many pixels) -> **422**.

``.npy`` / ``.npz`` arrays are read with numpy's own format reader, never unpickling
(``allow_pickle=False``), and their header is checked (dimensions, dtype, declared size
against :attr:`max_pixels`) before any array memory is allocated, so a small upload
cannot claim a huge array (a zip bomb or a lying header).
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from binpose.errors import ScanFormatError
from binpose.scans.types import Scan
from service.errors import ServiceError

__all__ = ["SCAN_FIELDS", "Upload", "check_fields", "sniff", "uploads_to_scan"]

SCAN_FIELDS = ("positions", "intensity", "scan")
"""The multipart fields ``POST /predict`` takes."""

_MAGIC = (
    (b"\x76\x2f\x31\x01", "exr", "an OpenEXR image"),
    (b"\x89PNG\r\n\x1a\n", "png", "a PNG image"),
    (b"\x93NUMPY", "npy", "a NumPy .npy array"),
    (b"PK\x03\x04", "npz", "a zip archive (.npz)"),
    (b"PK\x05\x06", "npz", "an empty zip archive (.npz)"),
    (b"\xff\xd8\xff", "jpeg", "a JPEG image"),
    (b"II*\x00", "tiff", "a TIFF image"),
    (b"MM\x00*", "tiff", "a TIFF image"),
    (b"GIF8", "gif", "a GIF image"),
    (b"BM", "bmp", "a BMP image"),
)
# Where the scan's path is used for anything (the Predictor looks for a bin.stl beside
# it), it points at no real folder: an upload never picks files of the server's disk.
_UPLOAD_DIR = Path("<upload>")


@dataclass(frozen=True)
class Upload:
    """One uploaded file: its form field, the client's file name and its bytes."""

    field: str
    filename: str | None
    data: bytes

    @property
    def label(self) -> str:
        """``"positions"`` or ``"positions (scan_000_positions.exr)"`` for messages."""
        name = (self.filename or "").replace("\n", " ").strip()[:120]
        return f"{self.field} ({name})" if name else self.field


def sniff(data: bytes) -> tuple[str | None, str]:
    """``(kind, description)`` of a file from its first bytes; kind None when unknown."""
    for magic, kind, text in _MAGIC:
        if data.startswith(magic):
            return kind, text
    if not data:
        return None, "an empty file"
    head = data[:8]
    printable = all(32 <= b < 127 or b in (9, 10, 13) for b in head)
    shown = head.decode("ascii") if printable else head.hex(" ")
    return None, f"data of no known file type (starting {shown!r})"


def _expect(upload: Upload, kinds: tuple[str, ...], what: str) -> str:
    if not upload.data:
        raise ServiceError(422, f"{upload.label}: empty file (0 bytes)", upload.field)
    kind, text = sniff(upload.data)
    if kind not in kinds:
        raise ServiceError(415, f"{upload.label}: expected {what}, got {text}", upload.field)
    return str(kind)


def _check_pixels(upload: Upload, height: int, width: int, max_pixels: int) -> None:
    if height * width > max_pixels:
        raise ServiceError(
            422,
            f"{upload.label}: the scan is {width}x{height} pixels, more than the server's "
            f"limit of {max_pixels} pixels (BINPOSE_MAX_IMAGE_PIXELS)",
            upload.field,
        )


def _format_error(upload: Upload, exc: ScanFormatError) -> ServiceError:
    return ServiceError(422, f"{upload.label}: {exc.message}", upload.field)


# -- .npy / .npz ----------------------------------------------------------------------------
def _read_npy_header(fp: Any, upload: Upload) -> tuple:
    fmt = np.lib.format
    try:
        version = fmt.read_magic(fp)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fp)
        elif version == (2, 0):
            shape, fortran, dtype = fmt.read_array_header_2_0(fp)
        else:
            raise ValueError(f"unsupported .npy format version {version}")
    except (ValueError, OSError, SyntaxError, EOFError) as exc:
        raise ServiceError(
            422, f"{upload.label}: unreadable .npy array ({exc})", upload.field
        ) from None
    return shape, fortran, dtype


def _check_array_header(
    upload: Upload, where: str, shape: tuple, dtype: np.dtype, expect_2d: bool, max_pixels: int
) -> None:
    if dtype.hasobject or dtype.fields is not None:
        raise ServiceError(
            422, f"{where}: object or structured arrays are not accepted ({dtype})", upload.field
        )
    if not np.issubdtype(dtype, np.floating):
        raise ServiceError(
            422, f"{where}: expected float32 values (mm), got dtype {dtype}", upload.field
        )
    if expect_2d:
        if len(shape) != 2:
            raise ServiceError(
                422, f"{where}: intensity must be (H, W), got shape {shape}", upload.field
            )
    elif len(shape) != 3 or shape[2] not in (3, 4):
        raise ServiceError(
            422,
            f"{where}: expected shape (H, W, 3) XYZ in mm or (H, W, 4) XYZ + intensity, got "
            f"{shape}",
            upload.field,
        )
    _check_pixels(upload, int(shape[0]), int(shape[1]), max_pixels)


def _read_array(
    open_fp: Callable[[], Any], upload: Upload, where: str, expect_2d: bool, max_pixels: int
) -> np.ndarray:
    """Check an .npy header, then read the array (never unpickling); 422 on any problem.

    ``open_fp`` returns a fresh file object at the array's start each time it is called:
    the header is read and checked first, so no memory is allocated for a bad one.
    """
    with open_fp() as fp:
        shape, _, dtype = _read_npy_header(fp, upload)
    _check_array_header(upload, where, tuple(shape), np.dtype(dtype), expect_2d, max_pixels)
    try:
        with open_fp() as fp:
            return np.lib.format.read_array(fp, allow_pickle=False)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, RuntimeError) as exc:
        raise ServiceError(
            422, f"{where}: unreadable array data (truncated or corrupt: {exc})", upload.field
        ) from None


def _load_npz(upload: Upload, max_pixels: int) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        archive = zipfile.ZipFile(io.BytesIO(upload.data))
        names = [n for n in archive.namelist() if not n.endswith("/")]
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise ServiceError(
            422, f"{upload.label}: unreadable .npz archive ({exc})", upload.field
        ) from None
    keys = {n.removesuffix(".npy"): n for n in names}
    with archive:
        if len(keys) == 1:
            (main,) = keys
            extra = None
        elif set(keys) == {"xyz", "intensity"}:
            main, extra = "xyz", "intensity"
        else:
            raise ServiceError(
                422,
                f"{upload.label}: an .npz scan holds one array (H, W, 3|4), or 'xyz' (H, W, 3) "
                f"and 'intensity' (H, W); found {sorted(keys) or 'no arrays'}",
                upload.field,
            )

        def member(key: str) -> Callable[[], Any]:
            return lambda: archive.open(keys[key])

        try:
            where = f"{upload.label} array {main!r}"
            arr = _read_array(member(main), upload, where, False, max_pixels)
            gray = None
            if extra is not None:
                where = f"{upload.label} array {extra!r}"
                gray = _read_array(member(extra), upload, where, True, max_pixels)
        except (zipfile.BadZipFile, OSError, EOFError, RuntimeError, NotImplementedError) as exc:
            raise ServiceError(
                422, f"{upload.label}: unreadable .npz member ({exc})", upload.field
            ) from None
    if extra is not None and arr.shape[2] != 3:
        raise ServiceError(
            422,
            f"{upload.label}: with a separate 'intensity', 'xyz' must be (H, W, 3), got "
            f"{arr.shape}",
            upload.field,
        )
    return arr, gray


def _array_scan(upload: Upload, max_pixels: int, z_range_mm: tuple[float, float] | None) -> Scan:
    from binpose.scans import scan_from_arrays

    kind = _expect(upload, ("npy", "npz"), "a NumPy .npy or .npz array (H, W, 3|4)")
    if kind == "npy":
        arr = _read_array(lambda: io.BytesIO(upload.data), upload, upload.label, False, max_pixels)
        gray = None
    else:
        arr, gray = _load_npz(upload, max_pixels)
    arr = arr.astype(np.float32, copy=False)
    if arr.shape[2] == 4:
        xyz, gray = arr[..., :3], arr[..., 3]
    else:
        xyz = arr
    if gray is not None:
        gray = np.asarray(gray).astype(np.float32, copy=False)
        if gray.shape != xyz.shape[:2]:
            raise ServiceError(
                422,
                f"{upload.label}: intensity is {gray.shape[1]}x{gray.shape[0]} but the "
                f"positions are {xyz.shape[1]}x{xyz.shape[0]} (width x height)",
                upload.field,
            )
    try:
        return scan_from_arrays(xyz, gray, path=_UPLOAD_DIR / upload.field, z_range_mm=z_range_mm)
    except ScanFormatError as exc:
        raise _format_error(upload, exc) from None


# -- EXR + PNG ------------------------------------------------------------------------------
def _files_scan(
    positions: Upload,
    intensity: Upload | None,
    max_pixels: int,
    z_range_mm: tuple[float, float] | None,
) -> Scan:
    from binpose.scans import decode_intensity_png, decode_positions_exr_raw, scan_from_arrays

    _expect(positions, ("exr",), "an OpenEXR positions image (XYZ float32, mm)")
    if intensity is not None:
        _expect(intensity, ("png",), "a PNG intensity image (8- or 16-bit gray)")
    try:
        xyz = decode_positions_exr_raw(positions.data, name=positions.label)
    except ScanFormatError as exc:
        raise _format_error(positions, exc) from None
    _check_pixels(positions, xyz.shape[0], xyz.shape[1], max_pixels)
    gray = None
    if intensity is not None:
        try:
            gray = decode_intensity_png(intensity.data, name=intensity.label)
        except ScanFormatError as exc:
            raise _format_error(intensity, exc) from None
        if gray.shape != xyz.shape[:2]:
            raise ServiceError(
                422,
                f"{intensity.label}: the intensity image is {gray.shape[1]}x{gray.shape[0]} "
                f"but the positions are {xyz.shape[1]}x{xyz.shape[0]} (width x height); they "
                "must match",
                intensity.field,
            )
    try:
        return scan_from_arrays(
            xyz, gray, path=_UPLOAD_DIR / positions.field, z_range_mm=z_range_mm
        )
    except ScanFormatError as exc:
        raise _format_error(positions, exc) from None


def check_fields(fields: set[str]) -> None:
    """Raise 422 unless ``fields`` is ``{positions}``, ``{positions, intensity}`` or ``{scan}``."""
    if "scan" in fields:
        if "positions" in fields or "intensity" in fields:
            others = sorted(fields - {"scan"})
            raise ServiceError(
                422,
                f"send either 'scan' (.npy/.npz) or 'positions' (+ 'intensity'), not both "
                f"(also got {', '.join(others)})",
                "scan",
            )
        return
    if "positions" not in fields:
        given = f" (got only {', '.join(sorted(fields))})" if fields else ""
        raise ServiceError(
            422,
            "no scan uploaded: send the positions EXR as multipart field 'positions' "
            f"(optionally the intensity PNG as 'intensity'), or an .npy/.npz as 'scan'{given}",
            "positions",
        )


def uploads_to_scan(
    uploads: dict[str, Upload],
    max_pixels: int,
    z_range_mm: tuple[float, float] | None = None,
) -> Scan:
    """Decode the uploaded files of one request into a scan.

    Args:
        uploads: field name -> :class:`Upload`; either ``positions`` (EXR, required) with
            an optional ``intensity`` (PNG), or ``scan`` (.npy/.npz, (H, W, 3) XYZ in mm,
            camera frame, or (H, W, 4) XYZ + intensity in [0, 1]).
        max_pixels: the largest width x height accepted.
        z_range_mm: the scanner's working range on Z (mm); None: the PhoXi range.

    Returns:
        A :class:`Scan` (xyz (H, W, 3) float32 mm, valid (H, W), intensity or None,
        ``dropped``: the pixels dropped as physically impossible, by reason).

    Raises:
        ServiceError: 415 / 422 naming the field and the problem.
    """
    check_fields(set(uploads))
    if "scan" in uploads:
        return _array_scan(uploads["scan"], max_pixels, z_range_mm)
    return _files_scan(uploads["positions"], uploads.get("intensity"), max_pixels, z_range_mm)
