"""Verify a bin pose against its scan: render the model into the scan's own pixel grid.

A structured scan is organised: pixel (u, v) holds the point the scanner measured along
that pixel's ray. So the scan itself tells where each pixel looks, without a calibration
file: a valid pixel's ray is the direction of its point, and the rays of the pixels
without a measurement come from a pinhole model fitted to the valid ones
(:func:`binpose.scans.pinhole.fit_pinhole`; when that fit does not explain the grid to
half a pixel, e.g. for an unorganised cloud, only the valid pixels are used).

:class:`PoseVerifier` casts these rays (every ``stride``-th pixel, at most
:attr:`VerifyConfig.max_rays`) against the bin mesh posed at ``T_cam_bin`` (open3d
``RaycastingScene``; the rays are moved into the bin frame, so one scene serves every
pose) and compares, for every pixel where the posed model is seen, the model's distance
``d_model`` along the ray with the observed one ``d_obs``; with ``r = d_obs - d_model``
and the tolerance ``tau`` (:attr:`VerifyConfig.inlier_mm`):

- **inlier**: ``|r| <= tau``, the model's surface was measured where it should be;
- **violation** (free space): ``r > tau``, the scanner saw *through* where the model
  says there is material, so the model cannot be there;
- **contents**: ``r < -tau`` and the observed point lies inside the posed bin's
  footprint, below 1.5 x its height: the bin's contents (a full bin hides its floor and
  inner walls). Expected, not evidence either way: neutral, counted apart from the
  occluded pixels so that the confidence can tell a full bin from a hidden one; the
  pixel stays in the denominator (hidden is not confirmed, and a pose sunk behind the
  scene cannot score on a handful of pixels);
- **occluded**: ``r < -tau`` elsewhere, something in front of the model (clutter): neutral;
- **unseeable**: no measurement where the scanner could not have measured the model
  under this pose: at grazing incidence (camera or projector, :attr:`VerifyConfig.
  grazing_deg`), or in the projector's shadow (:attr:`VerifyConfig.projector_mm`), cast
  by the posed model itself or by a measured surface in front of the segment to the
  projector; or a **weak return** on a dark bin (the scan's intensity map says pixels
  that dark are mostly not measured in this scan, :func:`weak_returns`, and the pixel is
  about as bright as the pose's inliers, so it looks like the bin's own surface).
  Neutral and out of the denominator; model pixels outside the image are
  never cast at all;
- **missing**: no measurement anywhere else: the scanner should have seen the model's
  surface there and saw nothing, **evidence against** the pose (as a violation is).

The score is ``inlier_share - violation_share - missing_share`` in [-1, 1], the shares
over the model's pixels the scanner could have measured (all but the unseeable ones).

**Is the pose pinned down?** A pose can fit what is visible and still be free to move: a
bin slid along a wall whose far end is out of view, a near-square bin turned by 90 deg.
:meth:`PoseVerifier.with_margins` scores the pose slid by :attr:`VerifyConfig.slide_mm`
both ways along each of the bin's axes, and turned by 90 deg about its z; each margin is
the pose's score minus the best of the moved poses'. A margin below
:attr:`VerifyConfig.min_margin` names a **free** direction (``x``, ``y``, ``z``, ``yaw90``):
the scan does not tell the pose from the moved one, and the pose is **ambiguous**, never
verified however well it fits.
A bin turned by 90 degrees can fit its rim well by point-to-plane distance, but its long
walls then hang over the floor: they are violations. The pose is scored for every element
of the bin's symmetry group (``R @ S``) and the best is kept, so the score is a property of
the pose class (equal for ``R`` and ``R @ diag(-1, -1, 1)`` of a symmetric mesh).

Frames and units: points and ``T_cam_bin`` in the camera frame, mm (bin -> camera);
distances along unit rays from the camera centre, mm.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from binpose._deps import import_open3d
from binpose.refine.bin_model import BinModel
from binpose.scans.pinhole import Pinhole, fit_pinhole
from binpose.symmetry import BIN_SYMMETRY, SymmetryGroup
from binpose.transforms import checked_transform, rot_z, with_rotation

__all__ = [
    "FEATURE_NAMES",
    "PoseVerifier",
    "ScanRays",
    "Verification",
    "VerifyConfig",
    "scan_rays",
    "weak_returns",
]

FEATURE_NAMES = (
    "inlier_share",
    "violation_share",
    "occluded_share",
    "missing_share",
    "inlier_rmse_mm",
    "log_model_pixels",
    "turn_margin",
    "slide_margin",
    "contents_share",
    "unseeable_share",
    "visible_inlier_share",
)
"""The verification features a calibration sees (:meth:`Verification.features`); a
calibration names the ones it uses (a subset: older files use the first ten)."""


@dataclass(frozen=True)
class VerifyConfig:
    """Parameters of the verification.

    Attributes:
        inlier_mm: ``tau``, the largest distance along a ray (mm) at which the observed
            surface still matches the model's.
        max_rays: at most this many pixel rays are cast (the pixel stride grows with the
            scan's size: stride 1 at 258x193, 2 at 516x386, 8 at 2064x1544).
        min_model_pixels: fewer pixels of the model that can give evidence and the score
            is -1 (the pose puts the bin out of the picture, or too small to judge).
        grazing_deg: a model pixel seen (by the camera or the projector) at an incidence
            beyond this many degrees is unseeable when unmeasured.
        projector_mm: the projector's centre in the camera frame, mm (a PhoXi-class
            scanner: beside the camera along +x; the simulator's 350 mm); None: shadows
            are not modelled (only grazing incidence explains a missing measurement).
        contents_height: contents reach up to this multiple of the bin's height above
            its bottom (items above the rim of a full bin).
        slide_mm: how far the pose is slid along each bin axis to test if it is pinned.
        min_margin: the least score margin over the slid and turned poses for a direction
            to count as pinned down.
        weak_valid_rate: an unmeasured pixel is a *weak return* when, in this scan, pixels
            of its intensity were measured less often than this (:func:`weak_returns`).
        weak_ratio: a weak return on the posed model is explained (unseeable: a dark bin)
            only when its intensity is at least the pose's median inlier intensity divided
            by this: the pixel looks like the bin's own surface, not like a dark floor under
            a wall that should be bright.
    """

    inlier_mm: float = 8.0
    max_rays: int = 60_000
    min_model_pixels: int = 30
    grazing_deg: float = 75.0
    projector_mm: tuple[float, float, float] | None = (350.0, 0.0, 0.0)
    contents_height: float = 1.5
    slide_mm: float = 25.0
    min_margin: float = 0.02
    weak_valid_rate: float = 0.5
    weak_ratio: float = 4.0

    def __post_init__(self) -> None:
        if not (self.inlier_mm > 0 and math.isfinite(self.inlier_mm)):
            raise ValueError(f"inlier_mm must be a positive number, got {self.inlier_mm}")
        if self.max_rays < 100:
            raise ValueError(f"max_rays must be >= 100, got {self.max_rays}")
        if self.min_model_pixels < 1:
            raise ValueError(f"min_model_pixels must be >= 1, got {self.min_model_pixels}")
        if not 0.0 < self.grazing_deg <= 90.0:
            raise ValueError(f"grazing_deg must be in (0, 90], got {self.grazing_deg}")
        if not (self.slide_mm > 0 and self.contents_height >= 1.0):
            raise ValueError("slide_mm must be > 0 and contents_height >= 1")
        if not (0.0 <= self.weak_valid_rate <= 1.0 and self.weak_ratio >= 1.0):
            raise ValueError("weak_valid_rate must be in [0, 1] and weak_ratio >= 1")


@dataclass(frozen=True)
class Verification:
    """How a pose agrees with its scan, per pixel (see the module docstring).

    Attributes:
        score: ``inlier_share - violation_share - missing_share``, in [-1, 1] (-1 with
            too few pixels).
        model_pixels: sampled pixels of the posed model the scanner could have measured
            (all but the unseeable ones).
        inlier_share: share of them measured on the model's surface (within ``tau``).
        violation_share: share seen through (observed farther than the model by > ``tau``).
        occluded_share: share with clutter in front (observed nearer by > ``tau``, outside
            the bin's footprint; the bin's contents are :attr:`contents_share`).
        missing_share: share without a measurement where the scanner could have measured.
        inlier_rmse_mm: RMS of ``r`` over the inliers, mm (0 when there are none).
        symmetry_index: the element of the symmetry group that scored best.
        stride: the pixel stride the rays were sampled at.
        pinhole: whether the scan's pixel grid was explained by a pinhole at the origin
            (:class:`ScanRays`). When not (an unorganised cloud, or an organised one not in
            the camera frame), the rays are only the valid points' directions from the
            origin and the pose is never marked verified.
        turn_margin: ``score`` minus the score of the same pose turned by 90 degrees about
            the bin's z axis (how clearly the scan tells the bin's orientation); None
            until :meth:`PoseVerifier.verify` is asked for it.
        slide_margins: ``score`` minus the best score of the pose slid by
            ``slide_mm`` either way along the bin's x, y and z axes, (3,); None until
            asked for (:meth:`PoseVerifier.with_margins`).
        free: the directions the scan does not pin down (``x``, ``y``, ``z``, ``yaw90``:
            margins below ``min_margin``); None until the margins are computed.
        contents_share: share of them hidden by the bin's contents.
        unseeable_share: share of all the posed model's pixels the scanner could not have
            measured (grazing incidence, projector shadow, weak returns of a dark bin).
        visible_inlier_share: share of inliers among the model pixels *not* hidden by the
            bin's contents (a full bin's pose is judged on what its contents leave in view;
            0 with fewer than ``min_model_pixels`` of them).
    """

    score: float
    model_pixels: int
    inlier_share: float
    violation_share: float
    occluded_share: float
    missing_share: float
    inlier_rmse_mm: float
    symmetry_index: int = 0
    stride: int = 1
    turn_margin: float | None = None
    pinhole: bool = True
    slide_margins: tuple[float, float, float] | None = None
    free: tuple[str, ...] | None = None
    contents_share: float = 0.0
    unseeable_share: float = 0.0
    visible_inlier_share: float = 0.0

    @property
    def slide_margin(self) -> float:
        """The smallest of :attr:`slide_margins` (0 until they are computed)."""
        return 0.0 if self.slide_margins is None else float(min(self.slide_margins))

    @property
    def ambiguous(self) -> bool:
        """Whether some direction is free (the margins computed and one below the least)."""
        return bool(self.free)

    def features(self) -> np.ndarray:
        """(len(FEATURE_NAMES),) float64 in the order of :data:`FEATURE_NAMES`."""
        return np.array(
            [
                self.inlier_share,
                self.violation_share,
                self.occluded_share,
                self.missing_share,
                self.inlier_rmse_mm,
                math.log1p(self.model_pixels),
                0.0 if self.turn_margin is None else self.turn_margin,
                self.slide_margin,
                self.contents_share,
                self.unseeable_share,
                self.visible_inlier_share,
            ],
            dtype=np.float64,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-able fields (with ``ambiguous``)."""
        d: dict[str, Any] = asdict(self)
        d["slide_margins"] = None if self.slide_margins is None else list(self.slide_margins)
        d["free"] = None if self.free is None else list(self.free)
        d["ambiguous"] = self.ambiguous
        return d


@dataclass(frozen=True)
class ScanRays:
    """The sampled pixel rays of one organised scan (see :func:`scan_rays`).

    Attributes:
        directions: (M, 3) float32 unit ray directions, camera frame.
        observed_mm: (M,) float32 observed distance along each ray, mm; NaN = no measurement.
        stride: the pixel stride of the sample.
        pinhole: whether the rays of invalid pixels came from a fitted pinhole (else the
            sample holds only valid pixels and ``missing_share`` is always 0).
        shape: (H, W) of the scan.
        depth_mm: (H, W) float32 the observed depth Z per pixel, mm; NaN = none.
        intrinsics: the fitted pinhole (None when :attr:`pinhole` is False).
        intensity: (M,) float32 the scan's intensity at each sampled pixel (NaN where
            none), or None for a scan without an intensity map.
        weak: (M,) bool, True for the unmeasured sampled pixels that are weak returns
            (:func:`weak_returns`), or None without an intensity map.
    """

    directions: np.ndarray
    observed_mm: np.ndarray
    stride: int
    pinhole: bool
    shape: tuple[int, int]
    depth_mm: np.ndarray | None = None
    intrinsics: Pinhole | None = None
    intensity: np.ndarray | None = None
    weak: np.ndarray | None = None


def weak_returns(
    intensity: np.ndarray, valid: np.ndarray, max_valid_rate: float = 0.5, bins: int = 48
) -> np.ndarray:
    """Which unmeasured pixels are weak returns: too dark for this scanner to measure.

    A structured-light scanner fails to decode a pixel whose return is too weak (a dark or
    black surface, little projector light). The scan itself tells how often pixels of a
    given brightness were measured: the pixels are grouped by intensity (``bins`` groups of
    equal width in log intensity, between the 0.1 and 99.9 percentiles), and an
    unmeasured pixel is weak when its group was measured less often than
    ``max_valid_rate``. Scanner-agnostic (no intensity scale assumed).

    Args:
        intensity: (H, W) float gray level >= 0 (any scale; non-finite = none).
        valid: (H, W) bool, True where a point was measured.
        max_valid_rate: the valid rate below which a group's unmeasured pixels are weak.
        bins: the number of intensity groups.

    Returns:
        (H, W) bool, True for unmeasured pixels of weakly measured intensity groups.
    """
    intensity = np.asarray(intensity, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if intensity.shape != valid.shape:
        raise ValueError(f"intensity {intensity.shape} and valid {valid.shape} differ")
    finite = np.isfinite(intensity)
    out = np.zeros(valid.shape, dtype=bool)
    if finite.sum() < bins:
        return out
    values = np.maximum(intensity[finite], 0.0)
    eps = 1e-3 * max(float(values.max()), 1e-12)  # log of a zero gray level
    logs = np.log(values + eps)
    lo, hi = np.percentile(logs, [0.1, 99.9])
    if not hi > lo:
        return out
    group = np.clip(((logs - lo) / (hi - lo) * bins).astype(np.int64), 0, bins - 1)
    counts = np.bincount(group, minlength=bins)
    measured = np.bincount(group, weights=valid[finite], minlength=bins)
    rate = measured / np.maximum(counts, 1)
    out[finite] = ~valid[finite] & (rate[group] < max_valid_rate)
    return out


def scan_rays(
    xyz: np.ndarray,
    valid: np.ndarray,
    max_rays: int = 60_000,
    intensity: np.ndarray | None = None,
    weak_valid_rate: float = 0.5,
) -> ScanRays:
    """Sample the pixel rays of an organised scan (every ``stride``-th row and column).

    Args:
        xyz: (H, W, 3) points, camera frame, mm (invalid pixels ignored).
        valid: (H, W) bool, True where a point was measured.
        max_rays: the stride is the smallest that keeps the sample at most this large.
        intensity: (H, W) the scan's intensity map (any scale), or None.
        weak_valid_rate: see :func:`weak_returns`.

    Returns:
        The :class:`ScanRays`.
    """
    xyz = np.asarray(xyz, dtype=np.float32)
    valid = np.asarray(valid, dtype=bool)
    if xyz.ndim != 3 or xyz.shape[2] != 3 or valid.shape != xyz.shape[:2]:
        raise ValueError(f"need xyz (H, W, 3) and valid (H, W), got {xyz.shape}, {valid.shape}")
    H, W = valid.shape
    stride = max(1, math.ceil(math.sqrt(H * W / max_rays)))
    sub = xyz[::stride, ::stride].reshape(-1, 3)
    ok = valid[::stride, ::stride].reshape(-1)
    dist = np.linalg.norm(sub, axis=1)
    ok &= dist > 0
    pin = fit_pinhole(xyz, valid)
    if pin is None:
        directions = sub[ok] / dist[ok, None]
        observed = dist[ok]
    else:
        fx, fy, cx, cy = pin.fx, pin.fy, pin.cx, pin.cy
        vv, uu = np.mgrid[0:H:stride, 0:W:stride]
        d = np.stack(
            [(uu.reshape(-1) - cx) / fx, (vv.reshape(-1) - cy) / fy, np.ones(uu.size)], axis=1
        )
        directions = d / np.linalg.norm(d, axis=1, keepdims=True)
        directions[ok] = sub[ok] / dist[ok, None]  # a measured pixel's own ray is exact
        observed = np.where(ok, dist, np.nan)
    inten = weak = None
    if intensity is not None and np.shape(intensity) == (H, W) and pin is not None:
        inten = np.asarray(intensity, dtype=np.float32)[::stride, ::stride].reshape(-1)
        weak = weak_returns(intensity, valid, weak_valid_rate)[::stride, ::stride].reshape(-1)
    return ScanRays(
        directions=np.ascontiguousarray(directions, dtype=np.float32),
        observed_mm=np.ascontiguousarray(observed, dtype=np.float32),
        stride=stride,
        pinhole=pin is not None,
        shape=(H, W),
        depth_mm=np.where(valid & (xyz[..., 2] > 0), xyz[..., 2], np.nan).astype(np.float32),
        intrinsics=pin,
        intensity=inten,
        weak=weak,
    )


class PoseVerifier:
    """Verification of any number of poses of one bin model in one scan.

    Built once per (scan, model): the sampled rays and the model's ray-casting scene (in
    the bin frame). :meth:`verify` then costs one ray cast per symmetry element, or one
    in all when the mesh is invariant under its symmetry (:attr:`twins_alike`, see
    :meth:`~binpose.refine.bin_model.BinModel.invariant_under`): the twins then place
    the same surface.

    Args:
        xyz: (H, W, 3) the scan's points, camera frame, mm.
        valid: (H, W) bool validity.
        model: the bin mesh (bin frame, mm).
        config: the verification parameters.
        symmetry: the bin's symmetry group (bin frame).
        intensity: (H, W) the scan's intensity map (any scale), or None: weak returns
            of a dark bin are then never explained (every missing pixel is evidence).
    """

    def __init__(
        self,
        xyz: np.ndarray,
        valid: np.ndarray,
        model: BinModel,
        config: VerifyConfig | None = None,
        symmetry: SymmetryGroup = BIN_SYMMETRY,
        intensity: np.ndarray | None = None,
    ) -> None:
        t0 = time.perf_counter()
        self.config = config or VerifyConfig()
        self.symmetry = symmetry
        self.rays = scan_rays(
            xyz, valid, self.config.max_rays, intensity, self.config.weak_valid_rate
        )
        self._directions = self.rays.directions.astype(np.float64)  # cast per pose
        self._o3d = o3d = import_open3d()
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(model.vertices.astype(np.float32)),
            o3d.core.Tensor(model.triangles.astype(np.uint32)),
        )
        self._bounds = model.bounds
        # a mesh its symmetry maps onto itself looks the same from every twin: cast one
        elements = list(enumerate(symmetry.elements))
        self.twins_alike = model.invariant_under(symmetry.elements[1:])
        self._elements = elements[:1] if self.twins_alike else elements
        # seconds spent verifying (building the verifier and every pose cast): the
        # "verify" share of a prediction's refinement time
        self.seconds = time.perf_counter() - t0

    def model_distances(self, T_cam_bin: np.ndarray) -> np.ndarray:
        """(M,) distance along each sampled ray to the posed model, mm (inf: no hit).

        Args:
            T_cam_bin: (4, 4) the pose, bin -> camera, mm.
        """
        return self._cast(T_cam_bin)[0]

    def _cast(self, T_cam_bin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sampled rays cast at the posed model: (M,) float64 distance (mm, inf: no
        hit) and (M, 3) float32 the hit triangle's normal, bin frame."""
        T = checked_transform(T_cam_bin, "T_cam_bin")
        R, t = T[:3, :3], T[:3, 3]
        # rays into the bin frame: origin R^T (0 - t), direction R^T d (unit, so t_hit is mm)
        rays = np.empty((len(self.rays.directions), 6), dtype=np.float32)
        rays[:, :3] = -R.T @ t
        rays[:, 3:] = self._directions @ R  # row form of R^T d
        out = self._scene.cast_rays(self._o3d.core.Tensor(rays))
        return out["t_hit"].numpy().astype(np.float64), out["primitive_normals"].numpy()

    def _unseeable(
        self, T: np.ndarray, d_model: np.ndarray, normals: np.ndarray, rays: np.ndarray
    ) -> np.ndarray:
        """(K,) bool: which of K unmeasured model pixels the scanner could not have measured
        under the pose ``T`` (4, 4): grazing incidence, or the projector's shadow.

        Args:
            d_model: (K,) distance to the model along each pixel's ray, mm.
            normals: (K, 3) the model's normal there, bin frame.
            rays: (K, 3) unit ray directions, camera frame.
        """
        cfg = self.config
        R, t = T[:3, :3], T[:3, 3]
        n_cam = normals.astype(np.float64) @ R.T
        p_cam = rays.astype(np.float64) * d_model[:, None]
        n_cam *= np.where(np.sum(n_cam * rays, axis=1) > 0, -1.0, 1.0)[:, None]  # face the camera
        cos_graze = math.cos(math.radians(cfg.grazing_deg))
        out = np.abs(np.sum(n_cam * rays, axis=1)) < cos_graze
        if cfg.projector_mm is None:
            return out
        proj = np.asarray(cfg.projector_mm, dtype=np.float64)
        to_proj = proj - p_cam
        r_proj = np.linalg.norm(to_proj, axis=1)
        cos_p = np.sum(n_cam * to_proj, axis=1) / np.maximum(r_proj, 1e-9)
        out |= cos_p < cos_graze  # grazing or facing away from the projector
        # shadow by the posed model itself: the segment from the surface to the projector
        start = p_cam + 0.5 * n_cam
        seg = np.empty((len(start), 6), dtype=np.float32)
        seg[:, :3] = (start - t) @ R  # bin frame
        seg[:, 3:] = (proj - start) @ R
        hit = self._scene.test_occlusions(self._o3d.core.Tensor(seg), tnear=1e-3, tfar=1.0)
        out |= hit.numpy().astype(bool)
        # shadow by a measured surface: a point of the segment hidden behind the scan
        pin, depth = self.rays.intrinsics, self.rays.depth_mm
        if pin is not None and depth is not None:
            Hh, Ww = depth.shape
            for f in np.linspace(0.05, 0.6, 12):  # up to 60 % of the way to the projector
                q = start + f * (proj - start)
                z = q[:, 2]
                ok = z > 1.0
                u = np.round(pin.fx * q[:, 0] / np.where(ok, z, 1.0) + pin.cx).astype(np.int64)
                v = np.round(pin.fy * q[:, 1] / np.where(ok, z, 1.0) + pin.cy).astype(np.int64)
                ok &= (u >= 0) & (u < Ww) & (v >= 0) & (v < Hh)
                obs = np.full(len(q), np.nan)
                obs[ok] = depth[v[ok], u[ok]]
                with np.errstate(invalid="ignore"):
                    out |= obs < z - cfg.inlier_mm
        return out

    def _in_footprint(self, T: np.ndarray, points_cam: np.ndarray) -> np.ndarray:
        """(K,) bool: which camera-frame points (K, 3) lie inside the posed bin's footprint
        (5 mm inside its outer box in x and y), from its bottom up to ``contents_height``
        times its height: where the bin's contents are."""
        p = (points_cam - T[:3, 3]) @ T[:3, :3]  # bin frame
        lo, hi = self._bounds
        height = hi[2] - lo[2]
        return (
            (p[:, 0] > lo[0] + 5.0)
            & (p[:, 0] < hi[0] - 5.0)
            & (p[:, 1] > lo[1] + 5.0)
            & (p[:, 1] < hi[1] - 5.0)
            & (p[:, 2] > lo[2] + 5.0)
            & (p[:, 2] < lo[2] + self.config.contents_height * height)
        )

    def _dark(self, seen: np.ndarray, measured: np.ndarray, inl: np.ndarray) -> np.ndarray:
        """(K,) bool over the K model pixels (``seen`` of the sample): the weak returns
        that look like the posed bin's own surface (module docstring; all False without
        an intensity map or with too few inliers to tell the bin's brightness)."""
        rays = self.rays
        out = np.zeros_like(measured)
        if rays.weak is None or rays.intensity is None:
            return out
        inten = rays.intensity[seen]
        lit = inten[inl & np.isfinite(inten)]
        if len(lit) < self.config.min_model_pixels:
            return out
        floor = float(np.median(lit)) / self.config.weak_ratio
        return ~measured & rays.weak[seen] & (inten >= floor)

    def _verify_one(self, T: np.ndarray, k: int) -> Verification:
        t0 = time.perf_counter()
        try:
            return self._score_one(T, k)
        finally:
            self.seconds += time.perf_counter() - t0

    def _score_one(self, T: np.ndarray, k: int) -> Verification:
        cfg = self.config
        d_all, n_all = self._cast(T)
        seen = np.isfinite(d_all)
        n_seen = int(seen.sum())
        d_model = d_all[seen]
        d_obs = self.rays.observed_mm[seen].astype(np.float64)
        dirs = self.rays.directions[seen]
        measured = np.isfinite(d_obs)
        r = np.where(measured, d_obs - d_model, 0.0)
        inl = measured & (np.abs(r) <= cfg.inlier_mm)
        viol = measured & (r > cfg.inlier_mm)
        front = measured & (r < -cfg.inlier_mm)
        contents = np.zeros_like(front)
        if front.any():
            idx = np.flatnonzero(front)
            contents[idx] = self._in_footprint(T, dirs[idx] * d_obs[idx, None])
        unseeable = np.zeros_like(measured)
        if (~measured).any():
            idx = np.flatnonzero(~measured)
            unseeable[idx] = self._unseeable(T, d_model[idx], n_all[seen][idx], dirs[idx])
        unseeable |= self._dark(seen, measured, inl)
        missing = ~measured & ~unseeable
        n = n_seen - int(unseeable.sum())
        base = max(n_seen, 1)
        if n < cfg.min_model_pixels:
            return Verification(
                -1.0, n, 0.0, 0.0, 0.0, 0.0, 0.0, k, self.rays.stride,
                pinhole=self.rays.pinhole,
                unseeable_share=float(unseeable.sum()) / base,
            )  # fmt: skip
        n_in, n_viol, n_miss = int(inl.sum()), int(viol.sum()), int(missing.sum())
        rmse = float(np.sqrt(np.mean(r[inl] ** 2))) if n_in else 0.0
        n_visible = n - int(contents.sum())
        return Verification(
            score=(n_in - n_viol - n_miss) / n,
            model_pixels=n,
            inlier_share=n_in / n,
            violation_share=n_viol / n,
            occluded_share=float((front & ~contents).sum()) / n,
            missing_share=n_miss / n,
            inlier_rmse_mm=rmse,
            symmetry_index=k,
            stride=self.rays.stride,
            pinhole=self.rays.pinhole,
            contents_share=float(contents.sum()) / n,
            unseeable_share=float(unseeable.sum()) / base,
            visible_inlier_share=n_in / n_visible if n_visible >= cfg.min_model_pixels else 0.0,
        )

    def verify(self, T_cam_bin: np.ndarray, margins: bool = False) -> Verification:
        """Verify one pose: the best over its symmetric equivalents.

        Args:
            T_cam_bin: (4, 4) the pose, bin -> camera, mm.
            margins: also score the pose turned and slid and fill the margins and the free
                directions (:meth:`with_margins`: seven more verifications).

        Returns:
            The :class:`Verification` of the best-scoring symmetric equivalent.
        """
        T = np.asarray(T_cam_bin, dtype=np.float64)
        best: Verification | None = None
        for k, S in self._elements:
            v = self._verify_one(with_rotation(T, T[:3, :3] @ S), k)
            if best is None or v.score > best.score:
                best = v
        assert best is not None
        return self.with_margins(best, T) if margins else best

    def with_turn_margin(self, verification: Verification, T_cam_bin: np.ndarray) -> Verification:
        """``verification`` (of the pose ``T_cam_bin``) with its :attr:`~Verification.
        turn_margin` filled in: only the pose turned by 90 degrees is cast, not the pose again.

        Args:
            verification: :meth:`verify` of ``T_cam_bin`` in this scan.
            T_cam_bin: (4, 4) the pose, bin -> camera, mm.
        """
        T = np.asarray(T_cam_bin, dtype=np.float64)
        turned = self.verify(with_rotation(T, T[:3, :3] @ rot_z(math.pi / 2)))
        return dataclasses.replace(verification, turn_margin=verification.score - turned.score)

    def with_margins(self, verification: Verification, T_cam_bin: np.ndarray) -> Verification:
        """``verification`` (of ``T_cam_bin``) with its turn and slide margins and the free
        directions filled in (module docstring: is the pose pinned down?).

        Args:
            verification: :meth:`verify` of ``T_cam_bin`` in this scan.
            T_cam_bin: (4, 4) the pose, bin -> camera, mm.
        """
        T = np.asarray(T_cam_bin, dtype=np.float64)
        v = self.with_turn_margin(verification, T)
        margins = []
        for axis in range(3):
            step = T[:3, axis] * self.config.slide_mm  # the bin's axis, camera frame
            moved = []
            for sign in (1.0, -1.0):
                S = T.copy()
                S[:3, 3] += sign * step
                moved.append(self.verify(S).score)
            margins.append(float(verification.score - max(moved)))
        least = self.config.min_margin
        free = [name for name, m in zip("xyz", margins, strict=True) if m < least]
        assert v.turn_margin is not None
        if v.turn_margin < least:
            free.append("yaw90")
        mx, my, mz = margins
        return dataclasses.replace(v, slide_margins=(mx, my, mz), free=tuple(free))
