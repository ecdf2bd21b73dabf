"""The one Predictor: checkpoint -> preprocess -> forward -> decode -> (ICP) -> Pose.

``binpose predict``, ``binpose evaluate``, the service's ``POST /predict`` and ``binpose
view --checkpoint`` all go through :class:`Predictor`; none re-implements loading,
preprocessing or decoding:

- the checkpoint is loaded once (:func:`binpose.checkpoint.load_checkpoint`; an
  ``.onnx`` written by ``binpose export`` through
  :func:`binpose.model.onnx_model.load_onnx_checkpoint`, run by onnxruntime);
- the scan becomes the network input through :func:`binpose.data.prepare_input` with the
  checkpoint's own :class:`~binpose.data.InputSpec` (the one preprocessing path of
  training, so there is no train/serve skew);
- the raw rotation output is decoded by the checkpoint's representation
  (``ckpt.config.representation.decode``), the translation comes from the model in mm;
- optionally the pose is refined (``refine="icp"``): the network's pose and further
  hypotheses (its symmetric twin, the pose turned by 90 degrees about the bin's z axis)
  are refined by ICP against the bin model and the one the scan verifies best is kept
  (:func:`binpose.refine.refine_and_select`); the bin model is the scene's ``bin.stl``
  beside the scan when there is one, else an open box of the checkpoint's or the
  caller's dimensions, else the dataset's most common bin (the grey box);
- every final pose, refined or not, is verified against its scan
  (:mod:`binpose.refine.verify`) and gets a calibrated ``confidence`` in [0, 1] and a
  ``verified`` flag (:mod:`binpose.refine.confidence`; the checkpoint's own
  ``<stem>.calibration.json`` when there is one, else binpose's shipped calibration).

Thread safety: a Predictor holds only read-only state after construction (the eval-mode
network, the checkpoint's descriptions, immutable bin models in a locked cache); every
call works on its own tensors under ``torch.inference_mode()``, so one Predictor can serve
a thread pool.

Frames and units: ``R_cam_bin`` maps bin-model coordinates to camera coordinates,
translations in mm, quaternions (x, y, z, w).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from binpose.errors import ScanFormatError
from binpose.scans.types import Scan
from binpose.transforms import orthonormalize, rotmat_to_quat_xyzw, rt_to_transform

__all__ = [
    "MIN_VALID_FRACTION",
    "MIN_VALID_POINTS",
    "REFINE_MODES",
    "Pose",
    "Predictor",
    "check_enough_points",
]

MIN_VALID_POINTS = 100
"""A scan with fewer measured points than this cannot show a bin: ScanFormatError."""

MIN_VALID_FRACTION = 0.01
"""A scan with a smaller share of measured pixels than this (1 %): ScanFormatError."""

REFINE_MODES = ("none", "icp")

RefineMode = Literal["none", "icp"]


def check_enough_points(scan: Scan) -> None:
    """Raise :class:`ScanFormatError` when a scan has too few measured points to use.

    The rule: at least :data:`MIN_VALID_POINTS` (100) valid pixels **and** at least
    :data:`MIN_VALID_FRACTION` (1 %) of all pixels valid. The message says how many pixels
    were dropped as physically impossible, and why (``scan.dropped``).
    """
    n = int(np.count_nonzero(scan.valid))
    frac = n / scan.valid.size if scan.valid.size else 0.0
    if n < MIN_VALID_POINTS or frac < MIN_VALID_FRACTION:
        dropped = getattr(scan, "dropped", None)
        why = f"; {dropped.describe()}" if dropped is not None and dropped.total else ""
        raise ScanFormatError(
            getattr(scan, "path", None),
            f"only {n} valid points ({frac:.2%} of {scan.valid.size} pixels{why}); at least "
            f"{MIN_VALID_POINTS} points and {MIN_VALID_FRACTION:.0%} of the pixels are "
            "needed to estimate a pose",
        )


@dataclass(frozen=True)
class Pose:
    """A bin pose estimated from one scan.

    Attributes:
        R_cam_bin: (3, 3) float64 proper rotation, bin -> camera (the final pose: after ICP
            when ``refined``).
        t_cam_bin_mm: (3,) float64 translation, camera frame, mm.
        quaternion_xyzw: (4,) unit quaternion of ``R_cam_bin``, (x, y, z, w), w >= 0.
        symmetric_equivalent: (3, 3) the same physical pose for a symmetric bin,
            ``R_cam_bin @ S`` with S the symmetry group's second element (for a rectangular
            bin ``diag(-1, -1, 1)``); equal to ``R_cam_bin`` for an asymmetric object.
        confidence: calibrated probability in [0, 1] that the final pose is correct
            (rotation < 5 degrees, translation < 10 mm), from its verification.
        verified: whether ``confidence`` reaches the calibration's threshold (chosen for
            99.5 % precision): a pose a robot may act on without a human look.
        valid_pixel_fraction: share of the scan's pixels with a measurement.
        refined: whether an ICP result replaced the network's pose.
        timing_ms: ``{"preprocess", "inference", "refine", "total"}`` in ms ("refine" is
            refinement and verification; in a batch,
            inference is the batch's forward time divided by the batch size).
        R_network: (3, 3) the network's rotation before refinement.
        t_network_mm: (3,) the network's translation before refinement, mm.
        refinement: refinement diagnostics (:meth:`binpose.refine.Selection.to_dict`: the
            candidates and the choice) or None when refinement was not asked for.
        verification: the final pose's verification
            (:meth:`binpose.refine.Verification.to_dict`).
        head_confidence: the rotation head's own score (Sym 10D's eigenvalue gap), or None.
        dropped_pixels: pixels dropped as physically impossible, by reason
            (:meth:`binpose.scans.DroppedPixels.to_dict`), or None when not known.
        calibration: ``{"source", "fitted_for_this_model"}``: the calibration file the
            confidence came from, and whether it was fitted for this checkpoint (else it is
            binpose's default: fit one with ``binpose calibrate``).
        path: the scan's file, when known.
        config: the checkpoint's rotation config name (e.g. ``"gs6d-ere"``).
        translation_source: ``"network"`` or ``"scan_median"`` (a model without a
            translation head: the median of the valid points, a rough placement).
    """

    R_cam_bin: np.ndarray
    t_cam_bin_mm: np.ndarray
    quaternion_xyzw: np.ndarray
    symmetric_equivalent: np.ndarray
    confidence: float
    verified: bool
    valid_pixel_fraction: float
    refined: bool
    timing_ms: dict[str, float]
    R_network: np.ndarray
    t_network_mm: np.ndarray
    refinement: dict[str, Any] | None = None
    path: str | None = None
    config: str = ""
    translation_source: str = "network"
    verification: dict[str, Any] | None = None
    head_confidence: float | None = None
    dropped_pixels: dict[str, Any] | None = None
    calibration: dict[str, Any] | None = None

    @property
    def T_cam_bin(self) -> np.ndarray:
        """(4, 4) float64 homogeneous transform, bin -> camera, mm."""
        return rt_to_transform(self.R_cam_bin, self.t_cam_bin_mm)

    @property
    def T_network(self) -> np.ndarray:
        """(4, 4) the network's pose before refinement."""
        return rt_to_transform(self.R_network, self.t_network_mm)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (lists of floats; keys as in the CLI's ``--json``)."""
        return {
            "path": self.path,
            "config": self.config,
            "rotation_matrix": self.R_cam_bin.tolist(),
            "quaternion_xyzw": self.quaternion_xyzw.tolist(),
            "translation_mm": self.t_cam_bin_mm.tolist(),
            "T_cam_bin": self.T_cam_bin.tolist(),
            "symmetric_equivalent": self.symmetric_equivalent.tolist(),
            "confidence": self.confidence,
            "verified": self.verified,
            "verification": self.verification,
            "head_confidence": self.head_confidence,
            "valid_pixel_fraction": self.valid_pixel_fraction,
            "dropped_pixels": self.dropped_pixels,
            "calibration": self.calibration,
            "refined": self.refined,
            "network": {
                "rotation_matrix": self.R_network.tolist(),
                "translation_mm": self.t_network_mm.tolist(),
            },
            "refinement": self.refinement,
            "translation_source": self.translation_source,
            "timing_ms": dict(self.timing_ms),
        }


@functools.lru_cache(maxsize=16)
def _box_model(bounds: tuple[tuple[float, ...], ...]) -> Any:
    """The (immutable, shared) box bin model of these outer bounds (mm, bin frame)."""
    from binpose.refine.bin_model import box_bin_model

    return box_bin_model(np.asarray(bounds, dtype=np.float64))


class Predictor:
    """Pose estimation with one checkpoint (see the module docstring).

    Build it with :meth:`from_checkpoint`. Attributes (read-only after construction):
    ``checkpoint`` (the loaded :class:`~binpose.checkpoint.Checkpoint`),
    ``config`` (its RotationConfig), ``input_spec``, ``symmetry``, ``device``, ``refine``.
    """

    def __init__(
        self,
        checkpoint: Any,
        model: Any,
        device: str = "cpu",
        refine: RefineMode = "none",
        icp_config: Any = None,
        bin_box_mm: Any = None,
        calibration: Any = None,
    ) -> None:
        from binpose.refine.confidence import calibration_for
        from binpose.refine.icp import IcpConfig
        from binpose.refine.select import RefineConfig

        if refine not in REFINE_MODES:
            raise ValueError(f"refine must be one of {REFINE_MODES}, got {refine!r}")
        self.checkpoint = checkpoint
        self.model = model
        self.device = device
        self.refine = refine
        self.config = checkpoint.config
        self.representation = self.config.representation
        self.input_spec = checkpoint.input_spec
        self.symmetry = checkpoint.symmetry
        if isinstance(icp_config, IcpConfig):
            icp_config = RefineConfig(icp=icp_config)
        self.refine_config: RefineConfig = icp_config or RefineConfig()
        # False: no calibration (binpose calibrate, which makes one): confidence NaN
        if calibration is False:
            self.calibration = None
        else:
            self.calibration = calibration or calibration_for(getattr(checkpoint, "path", None))
        fitted_on = None if self.calibration is None else self.calibration.info
        self.calibration_info = {
            "source": None if self.calibration is None else self.calibration.source,
            # a calibration is fitted for one model's poses; another model's is only a default
            "fitted_for_this_model": bool(
                fitted_on
                and fitted_on.get("checkpoint_fingerprint") == getattr(checkpoint, "fingerprint", 0)
            ),
        }
        if bin_box_mm is None:
            bin_box_mm = (checkpoint.meta or {}).get("bin_box_mm")
        self.bin_box_mm = None if bin_box_mm is None else np.asarray(bin_box_mm, float)
        if self.bin_box_mm is not None and self.bin_box_mm.shape != (3, 2):
            raise ValueError(
                f"bin_box_mm must be ((x0, x1), (y0, y1), (z0, z1)), got {bin_box_mm!r}"
            )

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        device: str = "cpu",
        refine: RefineMode = "none",
        *,
        icp_config: Any = None,
        bin_box_mm: Any = None,
        warmup: bool = True,
        calibration: Any = None,
    ) -> Predictor:
        """Load a checkpoint once and build its network in eval mode.

        Args:
            path: a binpose checkpoint (``best.pt``), ``"pretrained"``, or an ``.onnx``
                model written by ``binpose export`` (run by onnxruntime on the CPU:
                :mod:`binpose.model.onnx_model`).
            device: torch device for inference (``"cpu"``, ``"cuda"``, ``"cuda:1"``).
            refine: the default refinement of :meth:`predict` (``"none"`` or ``"icp"``).
            icp_config: :class:`binpose.refine.RefineConfig` (hypotheses, ICP,
                verification), or an :class:`binpose.refine.IcpConfig` for the ICP alone
                (None: the defaults).
            bin_box_mm: ``((x0, x1), (y0, y1), (z0, z1))`` outer bounds of the fallback box
                bin model (mm, bin frame) for scenes without ``bin.stl``; None takes
                ``meta["bin_box_mm"]`` from the checkpoint, else the grey box.
            warmup: run one forward pass on zeros now, so that the first real call's
                ``timing_ms`` does not include torch's one-time start-up.
            calibration: the confidence :class:`binpose.refine.Calibration`, or a path to
                a calibration JSON; None looks beside the checkpoint, then takes binpose's.

        Raises:
            CheckpointError: a missing, corrupt or incompatible checkpoint.
            CalibrationError: a calibration file that cannot be read.
        """
        from binpose.checkpoint import load_checkpoint
        from binpose.model.onnx_model import is_onnx_path, load_onnx_checkpoint
        from binpose.refine.confidence import load_calibration

        # the one dispatch point: predict, evaluate, calibrate, view and serve load here
        ckpt = load_onnx_checkpoint(path) if is_onnx_path(path) else load_checkpoint(path)
        if isinstance(calibration, str | Path):
            calibration = load_calibration(calibration)
        model = ckpt.build_model(device)
        predictor = cls(
            ckpt,
            model,
            device,
            refine,
            icp_config=icp_config,
            bin_box_mm=bin_box_mm,
            calibration=calibration,
        )
        if warmup:
            import torch

            with torch.inference_mode():
                model(torch.zeros((1, *predictor.input_spec.shape), device=device))
        return predictor

    # -- public API ------------------------------------------------------------------------
    def predict(self, scan: Scan, refine: RefineMode | None = None) -> Pose:
        """Estimate the bin pose in one scan.

        Args:
            scan: the scan (``xyz`` (H, W, 3) camera frame mm, ``valid`` (H, W)).
            refine: ``"none"`` / ``"icp"``; None uses the Predictor's default.

        Raises:
            ScanFormatError: fewer than 100 valid points or 1 % valid pixels.
        """
        return self.predict_batch([scan], refine=refine)[0]

    def predict_batch(self, scans: Sequence[Scan], refine: RefineMode | None = None) -> list[Pose]:
        """Estimate the poses of several scans with one forward pass.

        Args:
            scans: the scans; each is checked and preprocessed on its own.
            refine: as in :meth:`predict`.

        Returns:
            One :class:`Pose` per scan, in order.

        Raises:
            ScanFormatError: for the first scan with too few valid points.
        """
        import torch

        from binpose.data import prepare_input

        mode = self.refine if refine is None else refine
        if mode not in REFINE_MODES:
            raise ValueError(f"refine must be one of {REFINE_MODES}, got {mode!r}")
        if len(scans) == 0:
            return []
        prep_ms: list[float] = []
        inputs = []
        for scan in scans:
            t0 = time.perf_counter()
            check_enough_points(scan)
            inputs.append(torch.as_tensor(prepare_input(scan, self.input_spec)))
            prep_ms.append((time.perf_counter() - t0) * 1e3)

        t0 = time.perf_counter()
        with torch.inference_mode():
            x = torch.stack(inputs).to(self.device)
            out = self.model(x)
            raw = out["rotation"].float()
            R_t = self.representation.decode(raw)
            conf_t = self.representation.confidence(raw)
            t_mm = out.get("translation")
            R_all = R_t.double().cpu().numpy()
            conf = None if conf_t is None else conf_t.double().cpu().numpy().reshape(-1)
            t_all = None if t_mm is None else t_mm.double().cpu().numpy().reshape(-1, 3)
        infer_ms = (time.perf_counter() - t0) * 1e3 / len(scans)

        R_all = orthonormalize(R_all)
        poses = []
        for i, scan in enumerate(scans):
            poses.append(
                self._finish(
                    scan,
                    R_all[i],
                    None if t_all is None else t_all[i],
                    None if conf is None else float(conf[i]),
                    mode,
                    prep_ms[i],
                    infer_ms,
                )
            )
        return poses

    # -- internals -------------------------------------------------------------------------
    def bin_model_for(self, scan: Scan) -> Any:
        """The bin model ICP aligns: ``bin.stl`` beside the scan, else the box fallback."""
        from binpose.refine.bin_model import DEFAULT_BOX_BOUNDS_MM, load_bin_model_cached

        path = getattr(scan, "path", None)
        if path is not None:
            stl = Path(path).parent / "bin.stl"
            if stl.is_file():
                return load_bin_model_cached(stl)
        bounds = DEFAULT_BOX_BOUNDS_MM if self.bin_box_mm is None else self.bin_box_mm
        return _box_model(tuple(tuple(float(v) for v in row) for row in np.asarray(bounds)))

    def _finish(
        self,
        scan: Scan,
        R_net: np.ndarray,
        t_net: np.ndarray | None,
        head_confidence: float | None,
        mode: str,
        prep_ms: float,
        infer_ms: float,
    ) -> Pose:
        translation_source = "network"
        if t_net is None:  # no translation head: a rough placement from the points
            t_net = np.median(scan.xyz[scan.valid].astype(np.float64), axis=0)
            translation_source = "scan_median"
        R, t = R_net, np.asarray(t_net, dtype=np.float64)
        T_net = rt_to_transform(R, t)
        refinement = None
        t0 = time.perf_counter()
        model = self.bin_model_for(scan)
        if mode == "icp":
            from binpose.refine.select import refine_and_select

            sel = refine_and_select(
                scan.xyz, scan.valid, T_net, model, self.refine_config, self.symmetry
            )
            refinement = sel.to_dict()
            refined = sel.refined
            R, t = sel.T_cam_bin[:3, :3].copy(), sel.T_cam_bin[:3, 3].copy()
            verification = sel.verification
        else:
            from binpose.refine.select import verify_pose

            refined = False
            verification = verify_pose(
                scan.xyz, scan.valid, T_net, model, self.refine_config.verify, self.symmetry
            )
        refine_ms = (time.perf_counter() - t0) * 1e3
        if self.calibration is None:
            confidence, verified = math.nan, False
        else:
            confidence = self.calibration.confidence(verification)
            # rays from the origin that no pinhole explains: the verification is unreliable
            verified = self.calibration.verified(confidence) and verification.pinhole
        S = self.symmetry.elements[1] if len(self.symmetry) > 1 else np.eye(3)
        path = getattr(scan, "path", None)
        return Pose(
            R_cam_bin=R,
            t_cam_bin_mm=t,
            quaternion_xyzw=rotmat_to_quat_xyzw(R),
            symmetric_equivalent=R @ S,
            confidence=confidence,
            verified=verified,
            valid_pixel_fraction=float(scan.valid_fraction),
            refined=refined,
            timing_ms={
                "preprocess": prep_ms,
                "inference": infer_ms,
                "refine": refine_ms,
                "total": prep_ms + infer_ms + refine_ms,
            },
            R_network=R_net,
            t_network_mm=np.asarray(t_net, dtype=np.float64),
            refinement=refinement,
            path=None if path is None else str(path),
            config=str(self.config.name),
            translation_source=translation_source,
            verification=verification.to_dict(),
            head_confidence=head_confidence,
            dropped_pixels=None if scan.dropped is None else scan.dropped.to_dict(),
            calibration=dict(self.calibration_info),
        )
