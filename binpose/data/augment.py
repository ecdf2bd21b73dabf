"""Training augmentation of resized scans, applied to the points and the label together.

Every transformation keeps the sample self-consistent: the label still says where the bin
is in the (augmented) points. The pieces, applied in this order, each with a default and
an off-switch (its magnitude set to 0; :meth:`AugmentConfig.off` switches all off):

1. **Rigid motion** (``rotation_deg``, ``translation_mm``): a random rotation ``dR`` about
   a centre ``c`` (the bin's origin ``t`` by default) by an angle uniform in
   ``[0, rotation_deg]`` about a uniformly random axis, and a shift ``dt`` uniform in
   ``[-translation_mm, translation_mm]`` per camera axis. Valid points move as
   ``p' = dR (p - c) + c + dt``, the label as ``R' = dR R`` and
   ``t' = dR (t - c) + c + dt``; ``R'`` is then **re-canonicalised** (the reference code
   forgot this, so a motion that crossed the rule's boundary produced a label of the other
   symmetry class). Points keep their pixels: the image layout is not re-rendered, so for
   large motions the XYZ values and the pinhole layout disagree a little; the default
   angles keep that small.
2. **Depth noise** (``depth_noise_mm``): Gaussian noise along each pixel's viewing ray
   (structured-light scanners err mostly along the ray), std in mm.
3. **Pixel dropout** (``dropout``): each valid pixel becomes invalid with this probability.
4. **Intensity gain** (``intensity_gain``): the intensity image times a factor uniform in
   ``[1 - g, 1 + g]``, clipped to [0, 1].

Invalid pixels stay invalid and exactly 0 throughout. All randomness comes from the
``numpy.random.Generator`` passed in, so a seed fixes the result.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, NamedTuple

import numpy as np

from binpose._deps import import_cv2
from binpose.symmetry import canonicalize_bin_rotation

__all__ = [
    "AugmentConfig",
    "AugmentedSample",
    "apply_rigid_motion",
    "augment_sample",
    "axis_angle_to_rotmat",
    "sample_rigid_motion",
]

CENTRES = ("bin", "points")


@dataclass(frozen=True)
class AugmentConfig:
    """Magnitudes of the training augmentations; 0 switches one off.

    Attributes:
        rotation_deg: largest angle (degrees) of the random rotation about the centre.
        rotation_centre: ``"bin"`` (the label's translation: the bin stays where it is) or
            ``"points"`` (the centroid of the valid points).
        translation_mm: largest shift (mm) along each camera axis.
        depth_noise_mm: std (mm) of the Gaussian noise along each pixel's ray.
        dropout: probability that a valid pixel is dropped (set invalid), in [0, 1).
        intensity_gain: largest relative change of the intensity, in [0, 1).
    """

    rotation_deg: float = 10.0
    rotation_centre: str = "bin"
    translation_mm: float = 20.0
    depth_noise_mm: float = 0.5
    dropout: float = 0.01
    intensity_gain: float = 0.1

    def __post_init__(self) -> None:
        for name in ("rotation_deg", "translation_mm", "depth_noise_mm"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"AugmentConfig.{name} must be a number >= 0, got {value!r}")
        if self.rotation_deg > 180:
            raise ValueError(f"AugmentConfig.rotation_deg must be <= 180, got {self.rotation_deg}")
        for name in ("dropout", "intensity_gain"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0 <= value < 1):
                raise ValueError(f"AugmentConfig.{name} must be in [0, 1), got {value!r}")
        if self.rotation_centre not in CENTRES:
            raise ValueError(
                f"AugmentConfig.rotation_centre must be one of {CENTRES}, "
                f"got {self.rotation_centre!r}"
            )

    @classmethod
    def off(cls) -> AugmentConfig:
        """Every augmentation switched off (the identity)."""
        return cls(
            rotation_deg=0.0,
            translation_mm=0.0,
            depth_noise_mm=0.0,
            dropout=0.0,
            intensity_gain=0.0,
        )

    @property
    def enabled(self) -> bool:
        """True when at least one augmentation changes the sample."""
        return any(getattr(self, f.name) > 0 for f in fields(self) if f.name != "rotation_centre")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (for checkpoint metadata); inverse of :meth:`from_dict`."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> AugmentConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"AugmentConfig.from_dict: unknown keys {unknown}")
        return cls(**d)


class AugmentedSample(NamedTuple):
    """One augmented training sample.

    Attributes:
        xyz: (H, W, 3) float32 camera-frame points, mm; exactly 0 where invalid.
        valid: (H, W) bool.
        intensity: (H, W) float32 in [0, 1] (0 where invalid), or None.
        R: (3, 3) float64 canonical ``R_cam_bin`` of the moved bin.
        t: (3,) float64 ``t_cam_bin`` in mm of the moved bin.
    """

    xyz: np.ndarray
    valid: np.ndarray
    intensity: np.ndarray | None
    R: np.ndarray
    t: np.ndarray


def axis_angle_to_rotmat(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rodrigues' formula.

    Args:
        axis: (3,) rotation axis (any non-zero length; normalised here).
        angle_rad: rotation angle in radians (right-handed about ``axis``).

    Returns:
        (3, 3) float64 proper rotation.
    """
    a = np.asarray(axis, np.float64)
    norm = np.linalg.norm(a)
    if a.shape != (3,) or not norm > 0:
        raise ValueError(f"axis must be a non-zero (3,) vector, got {axis!r}")
    x, y, z = a / norm
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1.0 - math.cos(angle_rad)) * (K @ K)


def sample_rigid_motion(
    rng: np.random.Generator, rotation_deg: float, translation_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """A random small rigid motion.

    Args:
        rng: the random generator.
        rotation_deg: largest angle in degrees (angle uniform in [0, rotation_deg], axis
            uniform on the sphere).
        translation_mm: largest shift per axis in mm (uniform in [-a, a]).

    Returns:
        ``(dR (3, 3) float64, dt (3,) float64 mm)``.
    """
    axis = rng.normal(size=3)
    while not np.linalg.norm(axis) > 1e-12:  # pragma: no cover - probability zero
        axis = rng.normal(size=3)
    angle = math.radians(rng.uniform(0.0, rotation_deg)) if rotation_deg > 0 else 0.0
    dR = axis_angle_to_rotmat(axis, angle)
    dt = rng.uniform(-translation_mm, translation_mm, size=3) if translation_mm > 0 else np.zeros(3)
    return dR, dt


def apply_rigid_motion(
    xyz: np.ndarray,
    valid: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    dR: np.ndarray,
    dt: np.ndarray,
    centre: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move the valid points and the bin label by ``p -> dR (p - c) + c + dt``.

    Args:
        xyz: (H, W, 3) camera-frame points, mm.
        valid: (H, W) bool; invalid points are left exactly 0.
        R: (3, 3) ``R_cam_bin`` of the label.
        t: (3,) ``t_cam_bin`` in mm.
        dR: (3, 3) rotation of the motion (camera frame).
        dt: (3,) shift in mm (camera frame).
        centre: (3,) centre of the rotation, mm, camera frame.

    Returns:
        ``(xyz' (H, W, 3) float32, R' (3, 3) float64 re-canonicalised, t' (3,) float64)``.
    """

    cv2 = import_cv2()
    dR = np.asarray(dR, np.float64)
    c = np.asarray(centre, np.float64)
    shift = c + np.asarray(dt, np.float64) - dR @ c  # p' = dR p + shift
    valid = np.asarray(valid, bool)
    xyz = np.ascontiguousarray(xyz, dtype=np.float32)
    if xyz.ndim != 3 or xyz.shape[2] != 3 or valid.shape != xyz.shape[:2]:
        raise ValueError(f"xyz (H, W, 3) and valid (H, W) expected, got {xyz.shape}, {valid.shape}")
    # cv2.transform applies the 3x4 affine map per pixel (SIMD, no gather/scatter of the
    # valid points: about 20x faster than numpy at 516 x 386); invalid pixels back to 0.
    moved = cv2.transform(xyz, np.hstack([dR, shift[:, None]]))
    out = cv2.copyTo(moved, valid.view(np.uint8), np.zeros_like(xyz))
    R_new = canonicalize_bin_rotation(dR @ np.asarray(R, np.float64))
    t_new = dR @ np.asarray(t, np.float64) + shift
    return out, R_new, t_new


def augment_sample(
    xyz: np.ndarray,
    valid: np.ndarray,
    intensity: np.ndarray | None,
    R: np.ndarray,
    t: np.ndarray,
    rng: np.random.Generator,
    cfg: AugmentConfig,
) -> AugmentedSample:
    """Augment one resized training sample (see the module docstring for the pieces).

    The inputs are not modified.

    Args:
        xyz: (H, W, 3) camera-frame points, mm (exactly 0 where invalid).
        valid: (H, W) bool.
        intensity: (H, W) gray image in [0, 1], or None.
        R: (3, 3) canonical ``R_cam_bin``.
        t: (3,) ``t_cam_bin`` in mm.
        rng: ``numpy.random.Generator``; the same state gives the same sample.
        cfg: the magnitudes.

    Returns:
        :class:`AugmentedSample`: new arrays; the label re-canonicalised.
    """
    valid = np.asarray(valid, bool)
    xyz = np.asarray(xyz)
    if xyz.shape != (*valid.shape, 3):
        raise ValueError(f"xyz must be (H, W, 3) matching valid {valid.shape}, got {xyz.shape}")
    R = np.asarray(R, np.float64)
    t = np.asarray(t, np.float64)
    if R.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f"label must be R (3, 3) and t (3,), got {R.shape} and {t.shape}")

    if cfg.rotation_deg > 0 or cfg.translation_mm > 0:
        dR, dt = sample_rigid_motion(rng, cfg.rotation_deg, cfg.translation_mm)
        if cfg.rotation_centre == "bin":
            centre = t
        else:
            centre = np.asarray(xyz, np.float64)[valid].mean(axis=0) if valid.any() else t
        out, R_new, t_new = apply_rigid_motion(xyz, valid, R, t, dR, dt, centre)
    else:
        out = np.where(valid[..., None], xyz, np.float32(0)).astype(np.float32)
        R_new, t_new = canonicalize_bin_rotation(R), t.copy()
    out_valid = valid.copy()

    if cfg.depth_noise_mm > 0:
        # p += n p / |p|: whole-image arithmetic (invalid pixels are 0 and stay 0).
        noise = rng.standard_normal(out_valid.shape, dtype=np.float32)
        noise *= np.float32(cfg.depth_noise_mm)
        dist = np.sqrt(np.einsum("hwc,hwc->hw", out, out))
        noise /= np.maximum(dist, np.float32(1e-6))
        out += out * noise[..., None]

    if cfg.dropout > 0:
        drop = out_valid & (rng.random(out_valid.shape, dtype=np.float32) < cfg.dropout)
        out_valid &= ~drop
        out[drop] = 0.0

    out_i = None
    if intensity is not None:
        out_i = np.where(out_valid, np.asarray(intensity, np.float32), np.float32(0))
        if cfg.intensity_gain > 0:
            gain = rng.uniform(1.0 - cfg.intensity_gain, 1.0 + cfg.intensity_gain)
            out_i = np.clip(out_i * np.float32(gain), 0.0, 1.0).astype(np.float32)
    return AugmentedSample(out, out_valid, out_i, R_new, t_new)
