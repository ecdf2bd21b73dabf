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
  ``<stem>.calibration.json`` when there is one, else binpose's shipped calibration);
- the answer is binpose's one pose type, :class:`binpose.pose.Pose` (re-exported here):
  the final pose (``source`` ``"network"``, or the refinement's choice such as
  ``"network+icp"`` / ``"yaw90+icp/twin1"``) with its scores and diagnostics, holding the
  network's own pose before refinement in ``pose.network`` (``source="network"``).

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
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple, TypeAlias

import numpy as np

from binpose.bins.fill import DEFAULT_GRID, check_grid
from binpose.checkpoint import load_checkpoint
from binpose.data import prepare_input
from binpose.errors import CheckpointError, ScanFormatError
from binpose.model.onnx_model import is_onnx_path, load_onnx_checkpoint
from binpose.pose import REFINE_MODES, Pose, RefineMode, check_refine_mode
from binpose.pretrained import companion_path, is_pretrained, is_shipped_model, resolve_checkpoint
from binpose.refine.bin_model import (
    DEFAULT_BOX_BOUNDS_MM,
    BinModel,
    box_bin_model,
    load_bin_model_cached,
)
from binpose.refine.confidence import calibration_for, load_calibration
from binpose.refine.context import RefineContext
from binpose.refine.icp import IcpConfig
from binpose.refine.select import RefineConfig
from binpose.scans.types import Scan
from binpose.symmetry import SymmetryGroup
from binpose.transforms import orthonormalize

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from binpose.checkpoint import Checkpoint
    from binpose.refine.confidence import Calibration
    from binpose.refine.select import Selection
    from binpose.refine.verify import Verification
    from binpose.scans.roi import Roi

__all__ = [
    "MIN_VALID_FRACTION",
    "MIN_VALID_POINTS",
    "REFINE_MODES",
    "Pose",
    "Predictor",
    "RefineMode",
    "check_enough_points",
]

MIN_VALID_POINTS = 100
"""A scan with fewer measured points than this cannot show a bin: ScanFormatError."""

MIN_VALID_FRACTION = 0.01
"""A scan with a smaller share of measured pixels than this (1 %): ScanFormatError."""


def check_enough_points(scan: Scan) -> None:
    """Raise :class:`ScanFormatError` when a scan has too few measured points to use.

    The rule: at least :data:`MIN_VALID_POINTS` (100) valid pixels **and** at least
    :data:`MIN_VALID_FRACTION` (1 %) of all pixels valid. The message says how many pixels
    were dropped as physically impossible, and why (``scan.dropped``).
    """
    n = int(np.count_nonzero(scan.valid))
    frac = n / scan.valid.size if scan.valid.size else 0.0
    if n < MIN_VALID_POINTS or frac < MIN_VALID_FRACTION:
        dropped = scan.dropped
        why = f"; {dropped.describe()}" if dropped is not None and dropped.total else ""
        raise ScanFormatError(
            scan.path,
            f"only {n} valid points ({frac:.2%} of {scan.valid.size} pixels{why}); at least "
            f"{MIN_VALID_POINTS} points and {MIN_VALID_FRACTION:.0%} of the pixels are "
            "needed to estimate a pose",
        )


BinChoice: TypeAlias = "BinModel | Sequence[BinModel] | None"
"""A bin to align (a :class:`~binpose.refine.BinModel`), several to try (``--bin auto``),
or None (the scene's ``bin.stl``, else the box)."""


_KEEP = object()
"""``set_defaults``: leave this default as it is."""


def _finite_or_none(x: float) -> float | None:
    return float(x) if x == x and math.isfinite(x) else None


class _Aligned(NamedTuple):
    """One bin model refined (or only verified) against a scan (``Predictor._align``)."""

    source: str
    T: np.ndarray  # (4, 4) bin -> camera, mm
    refined: bool
    verification: Verification
    refinement: Selection | None
    confidence: float
    verified: bool
    model: BinModel
    verify_s: float  # seconds spent verifying

    @property
    def rank(self) -> tuple[bool, bool, float, float]:
        """The order ``--bin auto`` keeps the best of: verified, then unambiguous, then
        the higher confidence, then the higher verification score."""
        conf = self.confidence if self.confidence == self.confidence else -1.0
        v = self.verification
        return (bool(self.verified), not v.ambiguous, conf, float(v.score))


@functools.lru_cache(maxsize=16)
def _box_model(bounds: tuple[tuple[float, ...], ...]) -> BinModel:
    """The (immutable, shared) box bin model of these outer bounds (mm, bin frame)."""

    return box_bin_model(np.asarray(bounds, dtype=np.float64))


class Predictor:
    """Pose estimation with one checkpoint (see the module docstring).

    Build it with :meth:`from_checkpoint`. Attributes (read-only after construction):
    ``checkpoint`` (the loaded :class:`~binpose.checkpoint.Checkpoint`),
    ``config`` (its RotationConfig), ``input_spec``, ``symmetry``, ``device``, ``refine``.
    """

    def __init__(
        self,
        checkpoint: Checkpoint,
        model: Callable[..., Any],
        device: str = "cpu",
        refine: RefineMode = "none",
        icp_config: RefineConfig | IcpConfig | None = None,
        bin_box_mm: ArrayLike | None = None,
        calibration: Calibration | Literal[False] | None = None,
        bin_decode: str | None = None,
    ) -> None:
        self.checkpoint = checkpoint
        self.model = model
        self.device = device
        self.refine: RefineMode = check_refine_mode(refine)
        self.config = checkpoint.config
        if bin_decode is not None:  # a binned head decoded another way than it trained
            self.config = self.config.with_bin_decode(bin_decode)
        self.representation = self.config.representation
        self.input_spec = checkpoint.input_spec
        self.symmetry: SymmetryGroup = checkpoint.symmetry
        if isinstance(icp_config, IcpConfig):
            icp_config = RefineConfig(icp=icp_config)
        self.refine_config: RefineConfig = icp_config or RefineConfig()
        # False: no calibration (binpose calibrate, which makes one): confidence NaN
        self.calibration: Calibration | None = (
            None if calibration is False else calibration or calibration_for(checkpoint.path)
        )
        fitted_on = None if self.calibration is None else self.calibration.info
        self.calibration_info = {
            "source": None if self.calibration is None else self.calibration.source,
            "threshold": None if self.calibration is None else self.calibration.threshold,
            # a calibration is fitted for one model's poses; another model's is only a default
            "fitted_for_this_model": bool(
                fitted_on
                and fitted_on.get("checkpoint_fingerprint") == checkpoint.fingerprint
                # decoded another way than trained: not the poses it was fitted on
                and self.config.bin_decode == checkpoint.config.bin_decode
            ),
        }
        # the model that answers scans without an intensity image (from_checkpoint sets it)
        self.companion: Predictor | None = None
        if bin_box_mm is None:
            bin_box_mm = (checkpoint.meta or {}).get("bin_box_mm")
        self.bin_box_mm = None if bin_box_mm is None else np.asarray(bin_box_mm, float)
        if self.bin_box_mm is not None and self.bin_box_mm.shape != (3, 2):
            raise ValueError(
                f"bin_box_mm must be ((x0, x1), (y0, y1), (z0, z1)), got {bin_box_mm!r}"
            )
        # the bin(s) a scan is aligned to when a call names none (--bin, serve --bin):
        # None: the scene's bin.stl, else the box; a sequence: try each (--bin auto)
        self.default_bin: BinChoice = None

        # rows x columns of the fill level's grid (--fill-grid)
        self.fill_grid: tuple[int, int] = DEFAULT_GRID
        # the region of interest of every scan (--roi); None: the whole scan
        self.roi: Roi | None = None

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        device: str = "cpu",
        refine: RefineMode = "none",
        *,
        icp_config: RefineConfig | IcpConfig | None = None,
        bin_box_mm: ArrayLike | None = None,
        warmup: bool = True,
        calibration: Calibration | str | Path | Literal[False] | None = None,
        bin_decode: str | None = None,
        companion: str | Path | Literal[False] | None = None,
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
                a calibration JSON; None looks beside the checkpoint, then takes binpose's;
                False: none (every confidence NaN, nothing verified; ``binpose calibrate``).
            bin_decode: ``"soft"`` or ``"argmax"``: how a binned head (ids 3, 4, 13, 14)
                decodes its class logits; None: as it was trained (the checkpoint's).
            companion: a checkpoint without the intensity channel that answers the scans
                without an intensity image when this model needs one (:attr:`companion`);
                None: the shipped positions-only model for the shipped model (when
                installed), else none; False: none (such scans are refused).

        Raises:
            CheckpointError: a missing, corrupt or incompatible checkpoint.
            CalibrationError: a calibration file that cannot be read.
        """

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
            bin_decode=bin_decode,
        )
        if warmup:
            import torch

            with torch.inference_mode():
                model(torch.zeros((1, *predictor.input_spec.shape), device=device))
        comp = cls._companion_path(path, predictor, companion)
        if comp is not None:
            predictor.companion = cls.from_checkpoint(
                comp,
                device,
                refine,
                icp_config=icp_config,
                bin_box_mm=bin_box_mm,
                warmup=warmup,
                calibration=False if calibration is False else None,
                companion=False,
            )
            if predictor.companion.input_spec.uses_intensity:
                raise CheckpointError(
                    f"{comp}: a companion must not need the intensity image "
                    f"(its channels are {predictor.companion.input_spec.channels})"
                )
        return predictor

    @staticmethod
    def _companion_path(
        path: str | Path, predictor: Predictor, companion: str | Path | Literal[False] | None
    ) -> Path | None:
        """The companion checkpoint to load for ``path``, if any (:meth:`from_checkpoint`)."""

        if companion is False or not predictor.input_spec.uses_intensity:
            return None
        if companion is not None:
            return resolve_checkpoint(companion)
        shipped = companion_path()
        ours = is_pretrained(path) or is_shipped_model(path)  # the word or the file
        return shipped if ours and shipped.is_file() else None

    def set_defaults(
        self,
        *,
        bin_model: BinChoice | object = _KEEP,
        fill_grid: tuple[int, int] | object = _KEEP,
        roi: Roi | object | None = _KEEP,
    ) -> Predictor:
        """Set what every call uses unless it says otherwise, here and in the
        :attr:`companion`: the bin(s) (``--bin``, ``serve --bin``), the fill grid
        (``--fill-grid``) and the region of interest (``--roi``); an argument not given
        keeps its value (None clears a bin or a region). Returns self."""

        for who in (self, self.companion):
            if who is None:
                continue
            if bin_model is not _KEEP:
                who.default_bin = bin_model  # type: ignore[assignment]
            if fill_grid is not _KEEP:
                who.fill_grid = check_grid(fill_grid)  # type: ignore[arg-type]
            if roi is not _KEEP:
                who.roi = roi  # type: ignore[assignment]
        return self

    # -- public API ------------------------------------------------------------------------
    def predict(
        self,
        scan: Scan,
        refine: RefineMode | None = None,
        bin_model: BinChoice = None,
        roi: Roi | None = None,
    ) -> Pose:
        """Estimate the bin pose in one scan.

        Args:
            scan: the scan (``xyz`` (H, W, 3) camera frame mm, ``valid`` (H, W)).
            refine: ``"none"`` / ``"icp"``; None uses the Predictor's default.
            bin_model: the bin to align and verify (bin frame, mm), or several to try
                (``--bin auto``: the best-verified one is kept); None: :attr:`default_bin`,
                else :meth:`bin_model_for` the scan.
            roi: the region of interest (:class:`binpose.scans.roi.Roi`): pixels outside
                it are ignored by the network and the refinement; None: :attr:`roi`.

        Raises:
            ScanFormatError: fewer than 100 valid points or 1 % valid pixels.
        """
        return self.predict_batch([scan], refine=refine, bin_model=bin_model, roi=roi)[0]

    def predict_batch(
        self,
        scans: Sequence[Scan],
        refine: RefineMode | None = None,
        bin_model: BinChoice = None,
        roi: Roi | None = None,
    ) -> list[Pose]:
        """Estimate the poses of several scans with one forward pass.

        Args:
            scans: the scans; each is checked and preprocessed on its own.
            refine: as in :meth:`predict`.
            bin_model: as in :meth:`predict`, for every scan.
            roi: as in :meth:`predict`, for every scan.

        Returns:
            One :class:`Pose` per scan, in order.

        Raises:
            ScanFormatError: for the first scan with too few valid points.
        """
        mode = self.refine if refine is None else check_refine_mode(refine)
        region = self.roi if roi is None else roi
        if region is not None:
            scans = [region.apply(s) for s in scans]
        if self.companion is None or all(s.intensity is not None for s in scans):
            return self._predict_own(scans, mode, bin_model)
        # scans without an intensity image go to the companion, the others to this model
        out: list[Pose | None] = [None] * len(scans)
        for who in (self, self.companion):
            idx = [i for i, s in enumerate(scans) if self.answering(s) is who]
            if idx:
                batch = [scans[i] for i in idx]
                poses = who._predict_own(batch, mode, bin_model)
                for i, p in zip(idx, poses, strict=True):
                    out[i] = p
        return [p for p in out if p is not None]

    def answering(self, scan: Scan) -> Predictor:
        """The predictor that answers ``scan``: the :attr:`companion` for a scan without an
        intensity image when this model needs one, else this one."""
        if self.companion is not None and scan.intensity is None:
            return self.companion
        return self

    # -- internals -------------------------------------------------------------------------
    def _predict_own(
        self, scans: Sequence[Scan], mode: RefineMode, bin_model: BinChoice
    ) -> list[Pose]:
        """:meth:`predict_batch` with this model alone, ``mode`` checked."""
        import torch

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
                    bin_model,
                )
            )
        return poses

    def bin_model_for(self, scan: Scan) -> BinModel:
        """The bin model ICP aligns when none is named: ``bin.stl`` beside the scan (named
        ``scene``), else the box fallback (named ``default``)."""

        stl = Path(scan.path).parent / "bin.stl"
        if stl.is_file():
            return load_bin_model_cached(stl).named("scene")
        return self.fallback_bin()

    def fallback_bin(self) -> BinModel:
        """The box ICP aligns when no bin is named and no ``bin.stl`` is known (named
        ``default``): :attr:`bin_box_mm`, else the grey box's outer dimensions. The service
        names it for every upload without ``?bin=`` (an upload has no folder to look in)."""
        bounds = DEFAULT_BOX_BOUNDS_MM if self.bin_box_mm is None else self.bin_box_mm
        box = _box_model(tuple(tuple(float(v) for v in row) for row in np.asarray(bounds)))
        return box.named("default")

    def model_used(self, scan: Scan, pose: Pose) -> BinModel:
        """The bin model ``pose`` (of ``scan``, from this Predictor's defaults) aligns."""
        candidates = self._bin_candidates(scan, None)
        name = (pose.bin or {}).get("name")
        return next((m for m in candidates if m.name == name), candidates[0])

    def context_for(self, scan: Scan, bin_model: BinModel | None = None) -> RefineContext:
        """The refinement context of one scan: its bin model chosen once (``bin_model``,
        else a single :attr:`default_bin`, else :meth:`bin_model_for`) with this
        Predictor's settings and symmetry; with a calibration, refinement stops early
        once the network's pose refined verifies with clear margins."""

        model = bin_model
        if model is None:
            chosen = self.default_bin
            model = chosen if isinstance(chosen, BinModel) else self.bin_model_for(scan)
        return RefineContext(
            scan.xyz,
            scan.valid,
            model,
            self.refine_config,
            self.symmetry,
            intensity=scan.intensity,
            accept=None if self.calibration is None else (lambda v: self._judge(v)[1]),
        )

    def _finish(
        self,
        scan: Scan,
        R_net: np.ndarray,
        t_net: np.ndarray | None,
        head_confidence: float | None,
        mode: RefineMode,
        prep_ms: float,
        infer_ms: float,
        bin_model: BinChoice = None,
    ) -> Pose:
        """The final :class:`Pose` of one scan from the network's rotation and translation:
        refined (``mode == "icp"``) or not, verified, with its confidence."""
        translation_source = "network"
        if t_net is None:  # no translation head: a rough placement from the points
            t_net = np.median(scan.xyz[scan.valid].astype(np.float64), axis=0)
            translation_source = "scan_median"
        path, config = str(scan.path), str(self.config.name)
        network = Pose(
            "network",
            R_net,
            t_net,
            symmetry=self.symmetry,
            path=path,
            config=config,
            translation_source=translation_source,
        )
        t0 = time.perf_counter()
        candidates = self._bin_candidates(scan, bin_model)
        contexts = [self.context_for(scan, model) for model in candidates]
        if len(contexts) > 1 and mode == "icp" and self.refine_config.box_search is not None:
            # --bin auto: every bin without the box search first (a wrong bin never
            # verifies, so each would search); the search only where no bin is verified
            tried = [self._align(c.without_box_search(), network, mode) for c in contexts]
            if not any(a.verified for a in tried):
                tried = [self._align(c, network, mode) for c in contexts]
        else:
            tried = [self._align(c, network, mode) for c in contexts]
        best = max(tried, key=lambda a: a.rank)
        source, T, refined, verification, refinement, confidence, verified, model, _ = best
        verify_ms = sum(a.verify_s for a in tried) * 1e3
        bin_info = dict(model.info)
        if len(candidates) > 1:  # --bin auto: say what was tried
            bin_info["auto"] = [
                {
                    "name": a.model.name,
                    "source": a.source,
                    "confidence": _finite_or_none(a.confidence),
                    "verified": a.verified,
                }
                for a in tried
            ]
        fill = None
        if mode == "icp":  # the fill under the final pose of a refined prediction
            from binpose.bins.fill import fill_level

            try:
                fill = fill_level(scan.xyz, scan.valid, T, model, self.fill_grid).to_dict()
            except ValueError:  # a mesh with no floor seen from above (no open bin)
                fill = None
        refine_ms = (time.perf_counter() - t0) * 1e3
        return Pose(
            source,
            T[:3, :3],
            T[:3, 3],
            refined=refined,
            confidence=confidence,
            verified=verified,
            symmetry=self.symmetry,
            network=network,
            valid_pixel_fraction=float(scan.valid_fraction),
            timing_ms={
                "preprocess": prep_ms,
                "inference": infer_ms,
                "refine": refine_ms,
                "verify": verify_ms,  # the verification's part of refine
                "total": prep_ms + infer_ms + refine_ms,
            },
            refinement=refinement,
            verification=verification,
            head_confidence=head_confidence,
            dropped_pixels=None if scan.dropped is None else scan.dropped.to_dict(),
            calibration=dict(self.calibration_info),
            path=path,
            config=config,
            translation_source=translation_source,
            bin=bin_info,
            fill=fill,
        )

    def _bin_candidates(self, scan: Scan, bin_model: BinChoice) -> list[BinModel]:
        """The bin models to try on ``scan``: the one given, each of a sequence
        (``--bin auto``), else :attr:`default_bin`, else :meth:`bin_model_for`."""

        choice = self.default_bin if bin_model is None else bin_model
        if choice is None:
            return [self.bin_model_for(scan)]
        if isinstance(choice, BinModel):
            return [choice]
        models = list(choice)
        if not models:
            raise ValueError("bin_model: an empty sequence of bins")
        return models

    def _align(self, context: RefineContext, network: Pose, mode: RefineMode) -> _Aligned:
        """Refine (``icp``) or only verify (``none``) the network's pose against the bin
        model of one refinement context."""
        if mode == "icp":
            sel = context.refine(network.T_cam_bin)
            source, T, refined = sel.chosen.source, sel.T_cam_bin, sel.refined
            verification, refinement = sel.verification, sel
        else:
            source, T, refined = network.source, network.T_cam_bin, False
            verification, refinement = context.verify(T), None
        confidence, verified = self._judge(verification)
        return _Aligned(
            source,
            T,
            refined,
            verification,
            refinement,
            confidence,
            verified,
            context.model,
            context.verifier.seconds,
        )

    def _judge(self, verification: Verification) -> tuple[float, bool]:
        """``(confidence, verified)`` of a verification (NaN, False without calibration)."""
        if self.calibration is None:
            return math.nan, False
        confidence = self.calibration.confidence(verification)
        # rays from the origin that no pinhole explains: the verification is unreliable;
        # a pose the scan does not pin down (a free direction) is never verified
        ok = verification.pinhole and not verification.ambiguous
        return confidence, self.calibration.verified(confidence) and ok
