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
- **occluded**: ``r < -tau``, something in front of the model (clutter, the bin's
  content): neutral, neither for nor against the pose;
- **missing**: no measurement at that pixel (dropout, projector shadow): neutral.

The score is ``inlier_share - violation_share`` in [-1, 1], both shares over the model's
pixels (the covered share of the model's visible surface, minus the share it contradicts).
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
from dataclasses import asdict, dataclass

import numpy as np

from binpose.refine.bin_model import BinModel
from binpose.scans.pinhole import fit_pinhole
from binpose.symmetry import BIN_SYMMETRY, SymmetryGroup
from binpose.transforms import rot_z, with_rotation

__all__ = [
    "FEATURE_NAMES",
    "PoseVerifier",
    "ScanRays",
    "Verification",
    "VerifyConfig",
    "scan_rays",
]

FEATURE_NAMES = (
    "inlier_share",
    "violation_share",
    "occluded_share",
    "missing_share",
    "inlier_rmse_mm",
    "log_model_pixels",
    "turn_margin",
)
"""The verification features a calibration sees (:meth:`Verification.features`)."""


@dataclass(frozen=True)
class VerifyConfig:
    """Parameters of the verification.

    Attributes:
        inlier_mm: ``tau``, the largest distance along a ray (mm) at which the observed
            surface still matches the model's.
        max_rays: at most this many pixel rays are cast (the pixel stride grows with the
            scan's size: stride 1 at 258x193, 2 at 516x386, 8 at 2064x1544).
        min_model_pixels: fewer pixels of the model in view and the score is -1 (the pose
            puts the bin out of the picture, or too small to judge).
    """

    inlier_mm: float = 8.0
    max_rays: int = 60_000
    min_model_pixels: int = 30

    def __post_init__(self) -> None:
        if not (self.inlier_mm > 0 and math.isfinite(self.inlier_mm)):
            raise ValueError(f"inlier_mm must be a positive number, got {self.inlier_mm}")
        if self.max_rays < 100:
            raise ValueError(f"max_rays must be >= 100, got {self.max_rays}")
        if self.min_model_pixels < 1:
            raise ValueError(f"min_model_pixels must be >= 1, got {self.min_model_pixels}")


@dataclass(frozen=True)
class Verification:
    """How a pose agrees with its scan, per pixel (see the module docstring).

    Attributes:
        score: ``inlier_share - violation_share``, in [-1, 1] (-1 with too few pixels).
        model_pixels: sampled pixels where the posed model is seen.
        inlier_share: share of them measured on the model's surface (within ``tau``).
        violation_share: share seen through (observed farther than the model by > ``tau``).
        occluded_share: share with something in front (observed nearer by > ``tau``).
        missing_share: share without a measurement.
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
            ],
            dtype=np.float64,
        )

    def to_dict(self) -> dict[str, float | int | None]:
        """JSON-able fields."""
        return asdict(self)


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
    """

    directions: np.ndarray
    observed_mm: np.ndarray
    stride: int
    pinhole: bool
    shape: tuple[int, int]


def scan_rays(xyz: np.ndarray, valid: np.ndarray, max_rays: int = 60_000) -> ScanRays:
    """Sample the pixel rays of an organised scan (every ``stride``-th row and column).

    Args:
        xyz: (H, W, 3) points, camera frame, mm (invalid pixels ignored).
        valid: (H, W) bool, True where a point was measured.
        max_rays: the stride is the smallest that keeps the sample at most this large.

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
    return ScanRays(
        directions=np.ascontiguousarray(directions, dtype=np.float32),
        observed_mm=np.ascontiguousarray(observed, dtype=np.float32),
        stride=stride,
        pinhole=pin is not None,
        shape=(H, W),
    )


class PoseVerifier:
    """Verification of any number of poses of one bin model in one scan.

    Built once per (scan, model): the sampled rays and the model's ray-casting scene (in
    the bin frame). :meth:`verify` then costs one ray cast per symmetry element.

    Args:
        xyz: (H, W, 3) the scan's points, camera frame, mm.
        valid: (H, W) bool validity.
        model: the bin mesh (bin frame, mm).
        config: the verification parameters.
        symmetry: the bin's symmetry group (bin frame).
    """

    def __init__(
        self,
        xyz: np.ndarray,
        valid: np.ndarray,
        model: BinModel,
        config: VerifyConfig | None = None,
        symmetry: SymmetryGroup = BIN_SYMMETRY,
    ) -> None:
        from binpose._deps import import_open3d

        self.config = config or VerifyConfig()
        self.symmetry = symmetry
        self.rays = scan_rays(xyz, valid, self.config.max_rays)
        self._o3d = o3d = import_open3d()
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(model.vertices.astype(np.float32)),
            o3d.core.Tensor(model.triangles.astype(np.uint32)),
        )

    def model_distances(self, T_cam_bin: np.ndarray) -> np.ndarray:
        """(M,) distance along each sampled ray to the posed model, mm (inf: no hit).

        Args:
            T_cam_bin: (4, 4) the pose, bin -> camera, mm.
        """
        T = np.asarray(T_cam_bin, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T_cam_bin must be a finite (4, 4) transform, got {T.shape}")
        R, t = T[:3, :3], T[:3, 3]
        # rays into the bin frame: origin R^T (0 - t), direction R^T d (unit, so t_hit is mm)
        rays = np.empty((len(self.rays.directions), 6), dtype=np.float32)
        rays[:, :3] = -R.T @ t
        rays[:, 3:] = self.rays.directions @ R  # row form of R^T d
        hit = self._scene.cast_rays(self._o3d.core.Tensor(rays))["t_hit"].numpy()
        return hit.astype(np.float64)

    def _verify_one(self, T: np.ndarray, k: int) -> Verification:
        cfg = self.config
        d_model = self.model_distances(T)
        seen = np.isfinite(d_model)
        n = int(seen.sum())
        if n < cfg.min_model_pixels:
            return Verification(
                -1.0, n, 0.0, 0.0, 0.0, 0.0, 0.0, k, self.rays.stride, pinhole=self.rays.pinhole
            )
        d_obs = self.rays.observed_mm[seen].astype(np.float64)
        measured = np.isfinite(d_obs)
        r = d_obs[measured] - d_model[seen][measured]
        inl = np.abs(r) <= cfg.inlier_mm
        n_in, n_viol = int(inl.sum()), int((r > cfg.inlier_mm).sum())
        n_occ = int((r < -cfg.inlier_mm).sum())
        rmse = float(np.sqrt(np.mean(r[inl] ** 2))) if n_in else 0.0
        return Verification(
            score=(n_in - n_viol) / n,
            model_pixels=n,
            inlier_share=n_in / n,
            violation_share=n_viol / n,
            occluded_share=n_occ / n,
            missing_share=float((~measured).sum()) / n,
            inlier_rmse_mm=rmse,
            symmetry_index=k,
            stride=self.rays.stride,
            pinhole=self.rays.pinhole,
        )

    def verify(self, T_cam_bin: np.ndarray, turn_margin: bool = False) -> Verification:
        """Verify one pose: the best over its symmetric equivalents.

        Args:
            T_cam_bin: (4, 4) the pose, bin -> camera, mm.
            turn_margin: also verify the pose turned by 90 degrees about the bin's z axis
                and fill :attr:`Verification.turn_margin` (one more ray cast per element).

        Returns:
            The :class:`Verification` of the best-scoring symmetric equivalent.
        """
        T = np.asarray(T_cam_bin, dtype=np.float64)
        best: Verification | None = None
        for k, S in enumerate(self.symmetry.elements):
            v = self._verify_one(with_rotation(T, T[:3, :3] @ S), k)
            if best is None or v.score > best.score:
                best = v
        assert best is not None
        return self.with_turn_margin(best, T) if turn_margin else best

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
