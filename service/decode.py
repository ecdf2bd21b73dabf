"""Uploaded files -> :class:`~binpose.scans.Scan`, with a clear 4xx for every bad input.

The decoding itself is binpose's: the ``positions`` EXR (R, G, B or X, Y, Z channels) and
``intensity`` PNG through :func:`binpose.scans.decode_positions_exr_raw` and
:func:`~binpose.scans.decode_intensity_png`; the ``scan`` field (.npy, .npz, .pcd, .ply)
through :func:`binpose.scans.decode_any_scan`, the reader ``binpose predict`` uses for files.
This module only picks the status code and names the form field:

- a file that is not of its field's type at all (checked by its first bytes) -> **415**;
- a file of the right type that cannot be used (truncated, wrong channel count or dtype,
  wrong shape, intensity of another size, a point cloud without its size, too many
  pixels) -> **422**.

Every header (``.npy``/``.npz`` array headers, PCD ``WIDTH``/``HEIGHT``, PLY size, an X/Y/Z
EXR's data window) is checked against ``max_pixels`` before any pixel memory is allocated,
so a small upload cannot claim a huge scan (a zip bomb or a lying header); arrays are never
unpickled (:mod:`binpose.scans.arrays`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from binpose.errors import ScanFormatError
from binpose.scans import (
    MissingSizeError,
    decode_any_scan,
    decode_intensity_png,
    decode_positions_exr_raw,
    scan_from_arrays,
    scan_kind,
)
from binpose.scans.types import Scan
from service.errors import ServiceError

__all__ = ["SCAN_FIELDS", "SCAN_KINDS", "Upload", "check_fields", "sniff", "uploads_to_scan"]

SCAN_FIELDS = ("positions", "intensity", "scan")
"""The multipart fields ``POST /predict`` takes."""

SCAN_KINDS = ("npy", "npz", "pcd", "ply", "exr")
"""What the ``scan`` field takes (:func:`sniff` kinds): every format of binpose's reader
(an EXR sent as ``scan`` has no intensity; send it as ``positions`` with ``intensity``)."""
_SCAN_WHAT = (
    "a NumPy .npy/.npz array (H, W, 3|4), an organised PCD/PLY point cloud or a positions OpenEXR"
)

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
# An upload has no file: its scan's ``path`` is only a label naming the form field in
# messages ("<upload>/positions: only 12 valid points ..."). The bin an upload is aligned
# to is chosen explicitly by the route (?bin=, serve --bin, else the Predictor's
# fallback_bin), never looked up beside this label.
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
    cloud = scan_kind(data)
    if cloud in ("pcd", "ply"):
        return cloud, f"a {cloud.upper()} point cloud"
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


# -- the `scan` field: every format of binpose's shared reader --------------------------------
def _scan_field(
    upload: Upload,
    max_pixels: int,
    z_range_mm: tuple[float, float] | None,
    size: tuple[int, int] | None = None,
) -> Scan:
    """Decode the ``scan`` field with :func:`binpose.scans.decode_any_scan` (the CLI's
    reader): its header is checked against ``max_pixels`` before any pixel is allocated."""

    _expect(upload, SCAN_KINDS, _SCAN_WHAT)

    def check_size(width: int, height: int) -> None:
        _check_pixels(upload, height, width, max_pixels)

    try:
        scan = decode_any_scan(
            upload.data,
            name=upload.label,
            size=size,
            z_range_mm=z_range_mm,
            check_size=check_size,
        )
    except MissingSizeError as exc:
        raise ServiceError(
            422,
            f"{upload.label}: an unorganised point cloud of {exc.points} points without "
            "its width x height: give ?size=WxH, or a file that carries its size (a PCD "
            "organised as WIDTH x HEIGHT, a PLY with a header comment 'width W height H' or "
            "PhoXi's phoxi_frame_params)",
            upload.field,
        ) from None
    except ScanFormatError as exc:
        raise _format_error(upload, exc) from None
    return dataclasses.replace(scan, path=_UPLOAD_DIR / upload.field)


# -- EXR + PNG ------------------------------------------------------------------------------
def _files_scan(
    positions: Upload,
    intensity: Upload | None,
    max_pixels: int,
    z_range_mm: tuple[float, float] | None,
) -> Scan:
    _expect(positions, ("exr",), "an OpenEXR positions image (XYZ float32, mm)")
    if intensity is not None:
        _expect(intensity, ("png",), "a PNG intensity image (8- or 16-bit gray)")

    def check_size(width: int, height: int) -> None:
        _check_pixels(positions, height, width, max_pixels)

    try:
        xyz = decode_positions_exr_raw(positions.data, positions.label, check_size)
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
                "send either 'scan' (.npy/.npz/.pcd/.ply) or 'positions' (+ 'intensity'), "
                f"not both (also got {', '.join(others)})",
                "scan",
            )
        return
    if "positions" not in fields:
        given = f" (got only {', '.join(sorted(fields))})" if fields else ""
        raise ServiceError(
            422,
            "no scan uploaded: send the positions EXR as multipart field 'positions' "
            "(optionally the intensity PNG as 'intensity'), or an .npy/.npz/.pcd/.ply as "
            f"'scan'{given}",
            "positions",
        )


def uploads_to_scan(
    uploads: dict[str, Upload],
    max_pixels: int,
    z_range_mm: tuple[float, float] | None = None,
    size: tuple[int, int] | None = None,
) -> Scan:
    """Decode the uploaded files of one request into a scan.

    Args:
        uploads: field name -> :class:`Upload`; either ``positions`` (EXR, required) with
            an optional ``intensity`` (PNG), or ``scan``: .npy/.npz ((H, W, 3) XYZ in mm,
            camera frame, or (H, W, 4) XYZ + intensity in [0, 1]), or an organised .pcd /
            .ply point cloud carrying its size (:mod:`binpose.scans.formats`).
        max_pixels: the largest width x height accepted.
        z_range_mm: the scanner's working range on Z (mm); None: the PhoXi range.
        size: ``(width, height)`` of an unorganised PCD/PLY sent as ``scan``.

    Returns:
        A :class:`Scan` (xyz (H, W, 3) float32 mm, valid (H, W), intensity or None,
        ``dropped``: the pixels dropped as physically impossible, by reason).

    Raises:
        ServiceError: 415 / 422 naming the field and the problem.
    """
    check_fields(set(uploads))
    if "scan" in uploads:
        return _scan_field(uploads["scan"], max_pixels, z_range_mm, size)
    return _files_scan(uploads["positions"], uploads.get("intensity"), max_pixels, z_range_mm)
