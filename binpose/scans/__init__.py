"""Reading, writing, discovering, splitting, indexing and checking bin-dataset scans.

The format is described in ``docs/contracts.md`` and the module docstrings of
:mod:`binpose.scans.annotation` and :mod:`binpose.scans.exr`; the other scan files a
scanner SDK writes (other EXRs, .npy/.npz, .pcd, .ply) are read by
:func:`read_any_scan` (:mod:`binpose.scans.formats`). Importing this package is
cheap; OpenCV loads on the first read or write.
"""

from __future__ import annotations

from binpose.scans.annotation import Annotation, parse_annotation, read_annotation
from binpose.scans.arrays import decode_scan_array, read_scan_array
from binpose.scans.check import CheckReport, Problem, check_roots, check_scan
from binpose.scans.discovery import Discovery, ScanEntry, SkippedFile, discover
from binpose.scans.exr import (
    decode_positions_exr,
    decode_positions_exr_raw,
    positions_to_valid,
    read_positions_exr,
)
from binpose.scans.formats import (
    SCAN_SUFFIXES,
    MissingSizeError,
    collect_scan_paths,
    decode_any_scan,
    parse_size,
    read_any_scan,
    scan_kind,
)
from binpose.scans.images import decode_intensity_png, read_intensity_png
from binpose.scans.index import build_index, read_index, write_index
from binpose.scans.paths import SYNTHETIC_FLAG, ScanFiles, scan_files
from binpose.scans.reader import read_scan, scan_from_arrays
from binpose.scans.splits import Splits, make_splits, split_of
from binpose.scans.types import Scan
from binpose.scans.validity import WORKING_RANGE_MM, DroppedPixels, sanitize_positions
from binpose.scans.writer import mark_synthetic, write_prediction, write_scan

__all__ = [
    "SCAN_SUFFIXES",
    "SYNTHETIC_FLAG",
    "WORKING_RANGE_MM",
    "Annotation",
    "CheckReport",
    "Discovery",
    "DroppedPixels",
    "MissingSizeError",
    "Problem",
    "Scan",
    "ScanEntry",
    "ScanFiles",
    "SkippedFile",
    "Splits",
    "build_index",
    "check_roots",
    "check_scan",
    "collect_scan_paths",
    "decode_any_scan",
    "decode_intensity_png",
    "decode_positions_exr",
    "decode_positions_exr_raw",
    "decode_scan_array",
    "discover",
    "make_splits",
    "mark_synthetic",
    "parse_annotation",
    "parse_size",
    "positions_to_valid",
    "read_annotation",
    "read_any_scan",
    "read_index",
    "read_intensity_png",
    "read_positions_exr",
    "read_scan",
    "read_scan_array",
    "sanitize_positions",
    "scan_files",
    "scan_from_arrays",
    "scan_kind",
    "split_of",
    "write_index",
    "write_prediction",
    "write_scan",
]
