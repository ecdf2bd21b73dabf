"""Validity-aware resizing of structured point clouds (XYZ images with a validity mask).

Why not a plain image resize: invalid pixels of a scan are (0, 0, 0). The reference code
*meant* nearest-neighbour resizing but passed the flag in the wrong argument, so OpenCV
averaged, and every cell on the border of a hole got pulled towards the camera origin
(a cell half valid at Z = 1500 mm came out at Z = 750 mm). Averaging two surfaces across a
depth edge has the same effect in a milder form: "flying points" hanging in the air
between the front surface and the one behind.

The method here (``method="area"``, the default) is an **area average of the valid pixels
only, with a depth-spread guard**:

1. ``W`` = area-resized validity mask (the valid share of each target cell) and
   ``S`` = area-resized ``xyz * valid``; the cell's point is ``S / W``, the mean of its
   valid points alone, so invalid zeros never enter it.
2. A cell is valid when ``W >= min_valid_fraction`` (default 0.5: a majority rule, so
   the outline of the valid region neither grows nor shrinks on average).
3. The guard: ``Q`` = area-resized ``(z - c)^2 * valid`` gives each cell's RMS depth
   spread ``sqrt(Q / W - (S_z / W - c)^2)`` (``z`` is the camera-frame depth, ``c`` a
   constant that keeps float32 precise). A cell whose valid points spread in depth more
   than ``max_depth_spread_mm`` (default 10 mm) straddles a depth edge; it takes its
   nearest measured pixel (the source pixel at the cell centre; invalid if that one is)
   instead of the mean. For points from two surfaces ``D`` apart in depth, in shares ``p``
   and ``1 - p``, the mean depth lies ``min(p, 1 - p) * D`` from the nearer surface while
   the spread is ``sqrt(p (1 - p)) * D``, which is larger; so **no output point lies
   deeper than ``max_depth_spread_mm`` off a measured surface** (the test suite checks
   it), while flat or sloped cells keep the noise reduction of averaging (16 pixels per
   cell at the 4x downscale: the scanner's noise drops by 4x). Only depth counts: the
   lateral extent of a cell is its footprint (a few mm at the working sizes), not an
   edge; a floor at 70 degrees to the view ray spreads about 3 mm RMS in depth within one
   cell of the 258 x 193 input at 1.2 m.

``method="nearest"`` takes the source pixel at each cell's centre (OpenCV's
``INTER_NEAREST_EXACT`` rule): every output point is a real measurement, but the noise is
not reduced and thin structures alias. Both methods handle any factor, integer or not,
down or up (for upscaling OpenCV's ``INTER_AREA`` blends neighbours bilinearly, with
non-negative weights summing to one, so the mean, validity and spread formulas above hold
unchanged; integer upscaling is plain pixel replication).

OpenCV's ``cv2.resize(..., INTER_AREA)`` does the weighted sums: it is exact for
non-integer factors (fractional pixel coverage), fast, and well kept; the mean/spread
arithmetic around it is a few vectorised numpy operations. The intensity image goes
through the same mask: the mean intensity of the valid pixels of a cell, the nearest
pixel's intensity where the guard fired, 0 where the cell is invalid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from binpose._deps import import_cv2
from binpose.errors import ScanFormatError
from binpose.scans.types import Scan

__all__ = [
    "RESIZE_METHODS",
    "ResizeRule",
    "ResizedPoints",
    "nearest_indices",
    "resize_points",
    "resize_scan",
]

RESIZE_METHODS = ("area", "nearest")
"""``area``: mean of the valid pixels of each cell (with a depth-spread guard);
``nearest``: one measured pixel per cell. See :class:`ResizeRule`."""

_W_EPS = 1e-5  # float32 slack on the valid share (a half-valid cell can come out 0.4999999)


@dataclass(frozen=True)
class ResizeRule:
    """How a structured point cloud is resized to the network's input: the one place the
    resize settings are declared and checked.

    An :class:`~binpose.data.InputSpec` holds one (:attr:`InputSpec.resize_rule
    <binpose.data.InputSpec.resize_rule>`, stored in checkpoints as the spec's flat keys
    ``resize``, ``min_valid_fraction`` and ``max_depth_spread_mm``); every function that
    resizes takes it as one ``rule`` argument.

    Attributes:
        method: ``"area"`` (valid-only area mean with the depth-spread guard, the default)
            or ``"nearest"`` (one measured pixel per cell); see the module docstring.
        min_valid_fraction: ``area`` only: a target cell is valid when at least this share
            of its (area-weighted) source pixels is valid; in (0, 1].
        max_depth_spread_mm: ``area`` only: the largest RMS depth spread (mm) of a cell's
            valid points for which their mean is used; a cell that spreads more straddles a
            depth edge and takes its nearest measured pixel instead. ``None``: no guard.

    Raises:
        ValueError: an unknown method, or a parameter out of range (the message names it).

    Example:
        >>> import numpy as np
        >>> xyz = np.zeros((4, 4, 3), np.float32); xyz[..., 2] = 1000.0
        >>> ResizeRule(min_valid_fraction=0.75).apply(xyz, np.ones((4, 4), bool), 2, 2).valid.all()
        np.True_
    """

    method: str = "area"
    min_valid_fraction: float = 0.5
    max_depth_spread_mm: float | None = 10.0

    def __post_init__(self) -> None:
        if self.method not in RESIZE_METHODS:
            raise ValueError(f"resize method must be one of {RESIZE_METHODS}, got {self.method!r}")
        fraction = float(self.min_valid_fraction)
        if not (0.0 < fraction <= 1.0):
            raise ValueError(
                f"min_valid_fraction must be in (0, 1], got {self.min_valid_fraction!r}"
            )
        object.__setattr__(self, "min_valid_fraction", fraction)
        if self.max_depth_spread_mm is not None:
            spread = float(self.max_depth_spread_mm)
            if not spread > 0:  # NaN fails too
                raise ValueError(
                    "max_depth_spread_mm must be a positive number of mm or None, "
                    f"got {self.max_depth_spread_mm!r}"
                )
            object.__setattr__(self, "max_depth_spread_mm", spread)

    @property
    def is_finite(self) -> bool:
        """Whether every number is finite (what a checkpoint's JSON can hold)."""
        return self.max_depth_spread_mm is None or math.isfinite(self.max_depth_spread_mm)

    def apply(
        self,
        xyz: np.ndarray,
        valid: np.ndarray,
        width: int,
        height: int,
        intensity: np.ndarray | None = None,
    ) -> ResizedPoints:
        """Resize a structured point cloud by this rule (:func:`resize_points`' work).

        Args:
            xyz: (H, W, 3) camera-frame points in mm (any float dtype); values at invalid
                pixels are ignored.
            valid: (H, W) bool validity mask (non-finite points count as invalid too).
            width: target width W' in pixels (any positive int: down, up, non-integer).
            height: target height H' in pixels.
            intensity: optional (H, W) gray image in [0, 1], resized with the same mask.

        Returns:
            :class:`ResizedPoints` with (H', W', 3) float32 xyz in mm (exactly 0 where
            invalid), (H', W') bool valid and (H', W') float32 intensity (or None).

        Raises:
            ValueError: bad shapes or sizes.
        """
        xyz, valid, intensity = _check_inputs(xyz, valid, intensity, width, height)
        return _resize(xyz, valid, intensity, width, height, self)


DEFAULT_RULE = ResizeRule()
"""The default :class:`ResizeRule` (``area``, 0.5, 10 mm)."""


class ResizedPoints(NamedTuple):
    """A structured point cloud at the network's resolution.

    Attributes:
        xyz: (H, W, 3) float32, camera frame, mm; exactly 0 where ``valid`` is False.
        valid: (H, W) bool.
        intensity: (H, W) float32 in [0, 1] (0 where invalid), or None.
    """

    xyz: np.ndarray
    valid: np.ndarray
    intensity: np.ndarray | None


def nearest_indices(src: int, dst: int) -> np.ndarray:
    """Source index of each of ``dst`` target samples along one axis of length ``src``.

    The pixel under each target cell's centre: ``floor((j + 0.5) * src / dst)``, clipped to
    ``src - 1``: OpenCV's ``INTER_NEAREST_EXACT`` rule (symmetric, no half-pixel shift),
    except that a centre falling exactly on a pixel border takes the pixel after it.

    Returns:
        (dst,) int64 indices in [0, src).
    """
    j = np.arange(dst, dtype=np.float64)
    return np.minimum(np.floor((j + 0.5) * (src / dst)).astype(np.int64), src - 1)


def _check_inputs(
    xyz: np.ndarray, valid: np.ndarray, intensity: np.ndarray | None, width: int, height: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    xyz = np.asarray(xyz)
    valid = np.asarray(valid)
    if xyz.ndim != 3 or xyz.shape[2] != 3 or xyz.shape[0] < 1 or xyz.shape[1] < 1:
        raise ValueError(f"xyz must be (H, W, 3), got shape {xyz.shape}")
    if valid.shape != xyz.shape[:2]:
        raise ValueError(f"valid must be (H, W) = {xyz.shape[:2]}, got shape {valid.shape}")
    if intensity is not None:
        intensity = np.asarray(intensity, dtype=np.float32)
        if intensity.shape != xyz.shape[:2]:
            raise ValueError(
                f"intensity must be (H, W) = {xyz.shape[:2]}, got shape {intensity.shape}"
            )
    for name, value in (("width", width), ("height", height)):
        if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    # OpenCV wants C-contiguous buffers; a view (a crop, a strided slice) is copied once.
    xyz = np.ascontiguousarray(xyz, dtype=np.float32)
    valid = np.ascontiguousarray(valid, dtype=bool)
    if intensity is not None:
        intensity = np.ascontiguousarray(intensity)
    return xyz, valid, intensity


def _finite_valid(xyz: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``valid`` without the non-finite points (a full pass: used only when one was seen)."""
    return valid & np.isfinite(xyz).all(axis=-1)


def _masked(xyz: np.ndarray, valid: np.ndarray, intensity: np.ndarray | None) -> ResizedPoints:
    valid = _finite_valid(xyz, valid)
    out_xyz = np.where(valid[..., None], xyz, np.float32(0)).astype(np.float32)
    out_i = None if intensity is None else np.where(valid, intensity, np.float32(0))
    return ResizedPoints(out_xyz, valid, out_i)


def _nearest(
    xyz: np.ndarray, valid: np.ndarray, intensity: np.ndarray | None, width: int, height: int
) -> ResizedPoints:
    grid = np.ix_(nearest_indices(xyz.shape[0], height), nearest_indices(xyz.shape[1], width))
    return _masked(xyz[grid], valid[grid], None if intensity is None else intensity[grid])


def _area(
    xyz: np.ndarray,
    valid: np.ndarray,
    intensity: np.ndarray | None,
    width: int,
    height: int,
    rule: ResizeRule,
    force_mask: bool = False,
) -> ResizedPoints | None:
    """The valid-only area mean with the depth-spread guard; None when a non-finite value
    reached the sums (the caller cleans the mask and calls again with ``force_mask``)."""
    cv2 = import_cv2()
    size = (int(width), int(height))
    area = cv2.INTER_AREA
    v = valid.astype(np.float32)
    mask = valid.view(np.uint8)
    # xyz with every invalid pixel exactly 0. A Scan already is (its contract), and one
    # read-only pass (cv2.norm over the invalid pixels) is much cheaper than allocating and
    # writing a masked copy of a 2064 x 1544 x 3 image; cv2.norm ignores NaN, but a NaN
    # left there shows up in the sums and brings the caller back with force_mask.
    masked = xyz
    if force_mask or cv2.norm(xyz, cv2.NORM_INF, np.logical_not(valid).view(np.uint8)) != 0:
        masked = cv2.copyTo(xyz, mask, np.zeros_like(xyz))
    sums = cv2.resize(masked, size, interpolation=area)  # (h, w, 3): mean of xyz * valid
    share = cv2.resize(v, size, interpolation=area)  # (h, w): valid share of each cell
    if not np.isfinite(sums).all():
        return None
    out_valid = share >= np.float32(rule.min_valid_fraction) - np.float32(_W_EPS)
    safe = np.where(share > 0, share, np.float32(1))
    out_xyz = sums / safe[..., None]
    out_i = None
    if intensity is not None:
        masked_i = cv2.copyTo(intensity, mask, np.zeros_like(intensity))
        out_i = cv2.resize(masked_i, size, interpolation=area)
        out_i /= safe

    max_depth_spread_mm = rule.max_depth_spread_mm
    if max_depth_spread_mm is not None:
        # Second moment about the global mean depth (taken from the small resized arrays),
        # so that float32 keeps the few mm^2 the guard compares (z^2 itself is ~1e6 mm^2).
        cz = np.float32(float(sums[..., 2].sum(dtype=np.float64)) / float(share.sum()))
        dz2 = masked[..., 2] - cz
        dz2 *= v
        np.square(dz2, out=dz2)  # (z - cz)^2 at valid pixels, 0 elsewhere
        q = cv2.resize(dz2, size, interpolation=area)
        spread2 = q / safe - np.square(out_xyz[..., 2] - cz)
        guard = out_valid & (spread2 > np.float32(max_depth_spread_mm) ** 2)
        if guard.any():
            gy, gx = np.nonzero(guard)
            sy = nearest_indices(xyz.shape[0], height)[gy]
            sx = nearest_indices(xyz.shape[1], width)[gx]
            picked = xyz[sy, sx]
            out_xyz[gy, gx] = picked
            out_valid[gy, gx] = valid[sy, sx] & np.isfinite(picked).all(axis=-1)
            if out_i is not None and intensity is not None:
                out_i[gy, gx] = intensity[sy, sx]

    out_xyz[~out_valid] = 0.0
    if out_i is not None:
        out_i[~out_valid] = 0.0
    return ResizedPoints(out_xyz, out_valid, out_i)


def resize_points(
    xyz: np.ndarray,
    valid: np.ndarray,
    width: int,
    height: int,
    intensity: np.ndarray | None = None,
    *,
    method: str = DEFAULT_RULE.method,
    min_valid_fraction: float = DEFAULT_RULE.min_valid_fraction,
    max_depth_spread_mm: float | None = DEFAULT_RULE.max_depth_spread_mm,
) -> ResizedPoints:
    """Resize a structured point cloud without mixing invalid pixels or surfaces.

    See the module docstring for the method and why it was chosen. The keyword arguments
    are those of :class:`ResizeRule`; ``resize_points(..., **kw)`` is
    ``ResizeRule(**kw).apply(...)``.

    Args:
        xyz: (H, W, 3) camera-frame points in mm (any float dtype); values at invalid pixels
            are ignored.
        valid: (H, W) bool validity mask (non-finite points count as invalid too).
        width: target width W' in pixels (any positive int: down, up, non-integer factors).
        height: target height H' in pixels.
        intensity: optional (H, W) gray image in [0, 1], resized with the same mask logic.
        method: ``"area"`` (valid-only area mean with a spread guard) or ``"nearest"``.
        min_valid_fraction: ``area``: a target cell is valid when at least this share of
            it is valid, in (0, 1].
        max_depth_spread_mm: ``area``: the largest RMS depth spread (mm) of a cell's valid
            points that still gets their mean; wider cells take their nearest pixel.
            ``None``: no guard.

    Returns:
        :class:`ResizedPoints` with (H', W', 3) float32 xyz in mm (exactly 0 where invalid),
        (H', W') bool valid and (H', W') float32 intensity (or None).

    Raises:
        ValueError: bad shapes, sizes, method or parameters.
    """
    xyz, valid, intensity = _check_inputs(xyz, valid, intensity, width, height)
    rule = ResizeRule(method, min_valid_fraction, max_depth_spread_mm)
    return _resize(xyz, valid, intensity, width, height, rule)


def _resize(
    xyz: np.ndarray,
    valid: np.ndarray,
    intensity: np.ndarray | None,
    width: int,
    height: int,
    rule: ResizeRule,
) -> ResizedPoints:
    """The resize of checked inputs (:func:`_check_inputs`) by ``rule``."""
    if xyz.shape[:2] == (height, width):
        return _masked(xyz, valid, intensity)
    if rule.method == "nearest":
        return _nearest(xyz, valid, intensity, width, height)
    if not valid.any():
        return _empty(width, height, intensity)
    out = _area(xyz, valid, intensity, width, height, rule)
    if out is None:  # a point marked valid is NaN or inf: drop those and start again
        valid = _finite_valid(xyz, valid)
        if not valid.any():
            return _empty(width, height, intensity)
        out = _area(xyz, valid, intensity, width, height, rule, force_mask=True)
        if out is None:
            raise ValueError("xyz holds values too large to average in float32 (|x| > 1e30 mm?)")
    return out


def _empty(width: int, height: int, intensity: np.ndarray | None) -> ResizedPoints:
    return ResizedPoints(
        np.zeros((height, width, 3), np.float32),
        np.zeros((height, width), bool),
        None if intensity is None else np.zeros((height, width), np.float32),
    )


def resize_scan(
    scan: Scan,
    width: int,
    height: int,
    *,
    with_intensity: bool = False,
    rule: ResizeRule | None = None,
) -> ResizedPoints:
    """Resize a scan's points (and intensity, when asked) to ``width x height``.

    Args:
        scan: a :class:`~binpose.scans.Scan` (xyz (H, W, 3) mm, camera frame; valid (H, W)).
        width: target width in pixels.
        height: target height in pixels.
        with_intensity: resize and return the intensity too; raises when the scan has none.
        rule: the :class:`~binpose.data.ResizeRule`; None: the default one.

    Returns:
        :class:`ResizedPoints` (xyz (height, width, 3) float32 mm, valid, intensity or None).

    Raises:
        ScanFormatError: ``with_intensity`` and the scan has no intensity image.
    """
    if not isinstance(scan, Scan):
        raise ValueError(f"expected a binpose.scans.Scan, got {type(scan).__name__}")
    if with_intensity and scan.intensity is None:
        raise ScanFormatError(
            scan.path,
            "the model's input includes the intensity channel (xyzi/xyzin: the pretrained "
            "model does) but this scan has no intensity image "
            "(scan_NNN_intensitymap.png or scan_NNN_colors.png beside the positions EXR)",
        )
    try:
        return (DEFAULT_RULE if rule is None else rule).apply(
            scan.xyz, scan.valid, width, height, scan.intensity if with_intensity else None
        )
    except ValueError as exc:
        if isinstance(exc, ScanFormatError):
            raise
        raise ScanFormatError(scan.path, str(exc)) from exc
