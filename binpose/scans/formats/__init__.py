"""Read any scan file a scanner SDK writes: one reader for the CLI and the service.

A scan is an organised point cloud: per pixel of the camera, the measured point in the
**camera frame, in millimetres**. Accepted files (:func:`read_any_scan` on disk,
:func:`decode_any_scan` for uploaded bytes):

- the dataset's annotation ``scan_NNN.txt`` or positions ``scan_NNN_positions.exr``:
  :func:`binpose.scans.read_scan` (intensity PNG and annotation beside it);
- any other EXR: the dataset's layout (three float channels, X in B, Y in G, Z in R, as
  OpenCV reads and writes them) or channels named X, Y, Z (through OpenEXR;
  :mod:`binpose.scans.exr`). The intensity is read from a
  PNG beside it only when named after it (:func:`intensity_beside`); no annotation;
- ``.npy`` / ``.npz``: (H, W, 3) XYZ or (H, W, 4) XYZ + intensity in [0, 1], or an
  ``.npz`` with ``xyz`` + ``intensity`` (:mod:`binpose.scans.arrays`);
- ``.pcd`` (PCL): ASCII, binary or binary_compressed, organised as ``WIDTH`` x ``HEIGHT``
  (``HEIGHT`` > 1), NaN for points without a measurement (:func:`read_pcd`);
- ``.ply`` as PhoXi Control writes it: one vertex per pixel in row-major order, (0, 0, 0)
  for pixels without a measurement, the size from the file or from ``size``
  (:func:`read_ply`).

A file whose name ends otherwise is recognised by its first bytes (:func:`scan_kind`).
Whatever the format, validity is that of the dataset's EXRs
(:func:`binpose.scans.validity.sanitize_positions`): non-finite points, points at z <= 0 and
points outside the working range are dropped and counted in ``Scan.dropped`` (a PCD's
all-NaN points are PCL's "no measurement": unmeasured, like the dataset's (0, 0, 0), not
counted).

**Intensity** of a point cloud, scaled to [0, 1] (``intensity_to_unit``): a PCD field or PLY
property ``intensity``; else the gray of ``rgb`` (PCD) or ``red``/``green``/``blue`` (PLY),
with OpenCV's RGB -> gray weights, as the dataset's ``colors.png``; else PhoXi's
``Texture32`` (PLY). uint8 values are divided by 255, uint16 by 65535; other values are
taken as floats: non-finite and negative ones become 0, and when the largest exceeds 1 all
are divided by it (PhoXi's texture has no fixed range).

Every bad input is a one-line :class:`~binpose.errors.ScanFormatError` naming the file.

The readers live in one module per format; every name is importable from here as before:

- :mod:`.dispatch`: :func:`read_any_scan`, :func:`decode_any_scan`,
  :func:`intensity_beside` (the dataset's files, other EXRs, NumPy arrays and the clouds);
- :mod:`.pcd`: :func:`read_pcd`; :mod:`.ply`: :func:`read_ply`;
- :mod:`.collect`: :func:`collect_scan_paths`, :data:`SCAN_SUFFIXES`;
- :mod:`._common`: :func:`scan_kind`, :func:`parse_size`, :class:`MissingSizeError` and
  what the cloud readers share.
"""

from __future__ import annotations

from binpose.scans.formats._common import MissingSizeError, Size, parse_size, scan_kind
from binpose.scans.formats.collect import SCAN_SUFFIXES, collect_scan_paths
from binpose.scans.formats.dispatch import decode_any_scan, intensity_beside, read_any_scan
from binpose.scans.formats.pcd import read_pcd
from binpose.scans.formats.ply import read_ply
from binpose.scans.images import intensity_to_unit

__all__ = [
    "SCAN_SUFFIXES",
    "MissingSizeError",
    "Size",
    "collect_scan_paths",
    "decode_any_scan",
    "intensity_beside",
    "intensity_to_unit",
    "parse_size",
    "read_any_scan",
    "read_pcd",
    "read_ply",
    "scan_kind",
]
