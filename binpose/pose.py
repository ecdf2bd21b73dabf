"""binpose's one pose type: :class:`Pose`, for network, refined, annotated and file poses.

Every stage passes the same object on: the :class:`~binpose.predictor.Predictor` returns a
final ``Pose`` (refined and verified, with its scores and diagnostics) that holds the
network's own ``Pose`` in :attr:`Pose.network`; an annotation gives
``Pose(source="annotation", ...)`` (:meth:`binpose.scans.annotation.Annotation.pose`);
evaluation scores one against the other (:meth:`Pose.errors_to`); the review recording
draws them under their series labels (:meth:`Pose.relabel`); the service answers one.

Frames and units: ``R_cam_bin`` / ``T_cam_bin`` map bin-model coordinates to camera
coordinates (matrices act on column vectors); translations in **mm**, camera frame;
quaternions **(x, y, z, w)** with ``w >= 0``; errors in degrees and mm.

This module is cheap to import (numpy only; torch loads on the first quaternion, the
metrics on the first error), so the CLI's argument parsers and the service's schemas take
:data:`REFINE_MODES` / :data:`RefineMode` from here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, cast, get_args

import numpy as np
from numpy.typing import ArrayLike

from binpose.jsontypes import JsonDict
from binpose.symmetry import BIN_SYMMETRY, SymmetryGroup
from binpose.transforms import rotmat_to_quat_xyzw, rt_to_transform

if TYPE_CHECKING:
    from binpose.frames import OutputFrame
    from binpose.refine.select import Selection
    from binpose.refine.verify import Verification

__all__ = ["REFINE_MODES", "Pose", "PoseErrors", "RefineMode", "check_refine_mode"]

RefineMode = Literal["icp", "none"]
"""How a pose is refined: ``"icp"`` (the network's pose and its hypotheses refined by ICP,
the best-verified one kept) or ``"none"`` (the network's pose, verified)."""

REFINE_MODES: tuple[RefineMode, ...] = get_args(RefineMode)
"""``("icp", "none")``: the refinement modes, in the order the CLIs, the service's
validation messages and its OpenAPI schema list them."""


def check_refine_mode(mode: str) -> RefineMode:
    """``mode`` when it is one of :data:`REFINE_MODES`, else ValueError naming them."""
    if mode not in REFINE_MODES:
        raise ValueError(f"refine must be one of {REFINE_MODES}, got {mode!r}")
    return cast(RefineMode, mode)


@dataclass(frozen=True)
class PoseErrors:
    """Errors of one pose against another (usually the annotation).

    Attributes:
        rotation_deg: symmetry-aware geodesic rotation error, degrees, in [0, 180].
        translation_mm: Euclidean translation error, mm.
    """

    rotation_deg: float
    translation_mm: float


@dataclass(frozen=True, eq=False)
class Pose:
    """A bin pose in one scan, where it came from, and what is known about it.

    Only ``source``, ``R_cam_bin`` and ``t_cam_bin_mm`` are needed (positionally in that
    order); the rest defaults to "not known". The Predictor fills every field of a final
    pose. Poses compare by identity (``eq=False``): compare their arrays instead.

    Attributes:
        source: where the pose came from: ``"network"``, a refinement's choice
            (``"network+icp"``, ``"yaw90+icp/twin1"``, see :class:`binpose.refine.Candidate`),
            ``"annotation"``, ``"file"``, or a review series label (``"gs6d-ere+icp"``).
        R_cam_bin: (3, 3) float64 rotation, bin -> camera (a copy of what was given).
        t_cam_bin_mm: (3,) float64 translation of the bin's origin, camera frame, mm.
        refined: whether an ICP result replaced the network's pose.
        confidence: calibrated probability in [0, 1] that the pose is correct (rotation
            < 5 degrees, translation < 10 mm), from its verification; NaN when the
            predictor has no calibration; None when not judged (a network pose before
            refinement, an annotation, a file).
        verified: whether ``confidence`` reaches the calibration's threshold (chosen for
            99.5 % precision): a pose a robot may act on without a human look; None when
            not judged.
        symmetry: the object's symmetry group (right-acting); errors are the minimum over
            it and :attr:`symmetric_equivalent` uses its second element.
        network: for a final pose, the network's pose before refinement (source
            ``"network"``); None for a pose that is its own network pose or has none.
        valid_pixel_fraction: share of the scan's pixels with a measurement, or None.
        timing_ms: ``{"preprocess", "inference", "refine", "total"}`` in ms for a predicted
            pose ("refine" is refinement and verification; in a batch, inference is the
            batch's forward time divided by the batch size); empty when not measured.
        refinement: the refinement's :class:`~binpose.refine.select.Selection` (the
            hypotheses tried, their verifications, the one chosen and why; ``to_dict``
            and JSON through :meth:`to_dict`), or None when refinement was not asked for.
        verification: the pose's :class:`~binpose.refine.verify.Verification` (its
            shares, margins and free directions), or None when it was not verified.
        head_confidence: the rotation head's own score (Sym 10D's eigenvalue gap), or None.
        dropped_pixels: pixels dropped as physically impossible, by reason
            (:meth:`binpose.scans.DroppedPixels.to_dict`), or None when not known.
        calibration: ``{"source", "fitted_for_this_model"}``: the calibration file the
            confidence came from and whether it was fitted for this checkpoint, or None.
        path: the scan's file, when known.
        config: the checkpoint's rotation config name (e.g. ``"gs6d-ere"``), or "".
        translation_source: ``"network"``, or ``"scan_median"`` (a model without a
            translation head: the median of the valid points, a rough placement).
        bin: the bin the pose aligns (``name``, ``source``, ``size_mm``; with ``--bin
            auto`` also ``auto``: each bin tried, its confidence and verified flag).
        fill: the bin's fill level under this pose
            (:meth:`binpose.bins.fill.FillLevel.to_dict`), for a prediction with
            ``refine="icp"`` (None otherwise).

    Raises:
        ValueError: ``R_cam_bin`` not (3, 3) or ``t_cam_bin_mm`` not 3 numbers.

    Example:
        >>> import numpy as np
        >>> p = Pose("network", np.eye(3), [0.0, 0.0, 1200.0])
        >>> p.T_cam_bin[:3, 3].tolist(), p.quaternion_xyzw.tolist()
        ([0.0, 0.0, 1200.0], [0.0, 0.0, 0.0, 1.0])
        >>> p.symmetric_equivalent.diagonal().tolist()  # R @ diag(-1, -1, 1)
        [-1.0, -1.0, 1.0]
        >>> p.errors_to(Pose("annotation", p.symmetric_equivalent, p.t_cam_bin_mm))
        PoseErrors(rotation_deg=0.0, translation_mm=0.0)
    """

    source: str
    R_cam_bin: np.ndarray
    t_cam_bin_mm: np.ndarray
    refined: bool = False
    confidence: float | None = None
    verified: bool | None = None
    symmetry: SymmetryGroup = BIN_SYMMETRY
    network: Pose | None = None
    valid_pixel_fraction: float | None = None
    timing_ms: dict[str, float] = field(default_factory=dict)
    refinement: Selection | None = None
    verification: Verification | None = None
    head_confidence: float | None = None
    dropped_pixels: JsonDict | None = None
    calibration: JsonDict | None = None
    path: str | None = None
    config: str = ""
    translation_source: str = "network"
    bin: JsonDict | None = None
    fill: JsonDict | None = None

    def __post_init__(self) -> None:
        R = np.array(self.R_cam_bin, dtype=np.float64)
        t = np.array(self.t_cam_bin_mm, dtype=np.float64).reshape(-1)
        if R.shape != (3, 3) or t.shape != (3,):
            raise ValueError(f"expected R (3, 3) and t (3,), got {R.shape} and {t.shape}")
        if not isinstance(self.source, str):
            raise ValueError(f"source must be a str, got {type(self.source).__name__}")
        object.__setattr__(self, "R_cam_bin", R)
        object.__setattr__(self, "t_cam_bin_mm", t)

    @classmethod
    def from_transform(cls, T_cam_bin: ArrayLike, source: str, **kwargs: Any) -> Pose:
        """The pose of a (4, 4) homogeneous transform, bin -> camera, mm.

        Args:
            T_cam_bin: (4, 4) rigid transform (its bottom row is not checked).
            source: see :attr:`source`.
            **kwargs: any further field (``symmetry=``, ``refined=``, ...).

        Raises:
            ValueError: ``T_cam_bin`` is not (4, 4).
        """
        T = np.asarray(T_cam_bin, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_cam_bin must be (4, 4), got {T.shape}")
        return cls(source, T[:3, :3], T[:3, 3], **kwargs)

    # -- derived ---------------------------------------------------------------------------
    @property
    def T_cam_bin(self) -> np.ndarray:
        """(4, 4) float64 homogeneous transform, bin -> camera, mm."""
        return rt_to_transform(self.R_cam_bin, self.t_cam_bin_mm)

    @property
    def quaternion_xyzw(self) -> np.ndarray:
        """(4,) float64 unit quaternion of ``R_cam_bin``, (x, y, z, w), w >= 0."""
        return rotmat_to_quat_xyzw(self.R_cam_bin)

    @property
    def symmetric_equivalent(self) -> np.ndarray:
        """(3, 3) the same physical pose for a symmetric bin: ``R_cam_bin @ S`` with S the
        symmetry group's second element (``diag(-1, -1, 1)`` for a rectangular bin);
        ``R_cam_bin`` itself for an asymmetric object."""
        S = self.symmetry.elements[1] if len(self.symmetry) > 1 else np.eye(3)
        return self.R_cam_bin @ S

    @property
    def ambiguous(self) -> bool | None:
        """Whether the scan leaves a direction of this pose free (never verified then);
        None when the pose was not verified against its scan."""
        if self.verification is None or self.verification.free is None:
            return None
        return bool(self.verification.free)

    @property
    def free_directions(self) -> list[str]:
        """The directions the scan does not pin down: ``x``, ``y``, ``z`` (slides along
        the bin's axes) and ``yaw90`` (a turn by 90 degrees about its z); [] when pinned
        or not verified."""
        if self.verification is None:
            return []
        return list(self.verification.free or [])

    @property
    def unverified_reason(self) -> str | None:
        """Why this pose is not verified, in a few words; None when it is (or was never
        judged)."""
        if self.verified is not False:
            return None
        v = self.verification
        if v is not None and not v.pinhole:
            return "the scan's pixel grid is not a pinhole camera's: its check is unreliable"
        free = self.free_directions
        if free:
            names = {"x": "slid along x", "y": "slid along y", "z": "slid along z"}
            said = ", ".join(names.get(f, "turned by 90 deg") for f in free)
            return f"ambiguous: the scan fits the pose as well {said}"
        conf = self.confidence
        if conf is None or conf != conf:
            return (
                "no calibration: no confidence"
                if v is not None
                else "not verified against the scan"
            )
        thr = (self.calibration or {}).get("threshold")
        below = "" if thr is None else f" below the threshold {thr:.2f}"
        return f"confidence {conf:.2f}{below}"

    @property
    def network_pose(self) -> Pose:
        """The network's pose before refinement: :attr:`network`, else this pose."""
        return self if self.network is None else self.network

    @property
    def R_network(self) -> np.ndarray:
        """(3, 3) the network's rotation before refinement (bin -> camera)."""
        return self.network_pose.R_cam_bin

    @property
    def t_network_mm(self) -> np.ndarray:
        """(3,) the network's translation before refinement, camera frame, mm."""
        return self.network_pose.t_cam_bin_mm

    @property
    def T_network(self) -> np.ndarray:
        """(4, 4) the network's pose before refinement, bin -> camera, mm."""
        return self.network_pose.T_cam_bin

    # -- operations ------------------------------------------------------------------------
    def relabel(self, source: str) -> Pose:
        """The same pose (every field kept) under another :attr:`source`."""
        return dataclasses.replace(self, source=source)

    def errors_to(self, other: Pose | np.ndarray) -> PoseErrors:
        """This pose's errors against ``other`` (usually the annotation).

        Through :func:`binpose.metrics.rotation_error_deg` (the minimum over this pose's
        :attr:`symmetry`) and :func:`binpose.metrics.translation_error_mm`, the functions
        ``binpose evaluate`` and the review use.

        Args:
            other: a :class:`Pose`, or a (4, 4) transform bin -> camera (mm).

        Raises:
            ValueError: a transform that is not (4, 4).
        """
        from binpose.metrics import rotation_error_deg, translation_error_mm

        ref = other if isinstance(other, Pose) else Pose.from_transform(other, "reference")
        rot = rotation_error_deg(self.R_cam_bin, ref.R_cam_bin, symmetries=self.symmetry)
        trans = translation_error_mm(self.t_cam_bin_mm, ref.t_cam_bin_mm)
        return PoseErrors(rotation_deg=float(rot), translation_mm=float(trans))

    def to_dict(self, frame: OutputFrame | None = None) -> JsonDict:
        """A JSON-able dict (lists of floats; the keys of ``binpose predict --json``, and
        the pose fields of the service's ``PredictResponse``: one serialiser for both).

        ``network`` holds the network's rotation and translation (this pose's own when it
        has no :attr:`network`); ``source`` and ``symmetry`` are not part of it. ``frame``
        and ``units`` say the frame of the top-level fields (always the camera's, mm);
        with an ``OutputFrame`` other than the camera's, ``output`` holds the pose in it.

        Args:
            frame: the output frame of a cell (:func:`binpose.frames.load_extrinsic`), or
                None (camera frame only).
        """
        d: JsonDict = {
            "path": self.path,
            "config": self.config,
            "frame": "camera",
            "units": "mm",
            "rotation_matrix": self.R_cam_bin.tolist(),
            "quaternion_xyzw": self.quaternion_xyzw.tolist(),
            "translation_mm": self.t_cam_bin_mm.tolist(),
            "T_cam_bin": self.T_cam_bin.tolist(),
            "symmetric_equivalent": self.symmetric_equivalent.tolist(),
            "confidence": self.confidence,
            "verified": self.verified,
            "ambiguous": self.ambiguous,
            "free_directions": self.free_directions,
            "unverified_reason": self.unverified_reason,
            "verification": None if self.verification is None else self.verification.to_dict(),
            "head_confidence": self.head_confidence,
            "valid_pixel_fraction": self.valid_pixel_fraction,
            "dropped_pixels": self.dropped_pixels,
            "calibration": self.calibration,
            "refined": self.refined,
            "network": {
                "rotation_matrix": self.R_network.tolist(),
                "translation_mm": self.t_network_mm.tolist(),
            },
            "refinement": None if self.refinement is None else self.refinement.to_dict(),
            "translation_source": self.translation_source,
            "bin": self.bin,
            "fill": self.fill,
            "timing_ms": dict(self.timing_ms),
        }
        if frame is not None and not frame.is_camera:
            d["output"] = frame.pose_dict(self.T_cam_bin)
        return d
