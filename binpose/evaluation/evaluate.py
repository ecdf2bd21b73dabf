"""Run checkpoints over a split through the Predictor and collect per-scan errors.

Each scan is read once and given to every checkpoint's :class:`~binpose.predictor.Predictor`
(no checkpoint re-implements loading or decoding). Errors are the symmetry-aware geodesic
rotation error (:func:`binpose.metrics.rotation_error_deg` over the checkpoint's symmetry
group, degrees) and the Euclidean translation error (:func:`binpose.metrics.
translation_error_mm`, mm) against the det-fixed annotation. With ICP each scan is
predicted once with refinement, and both the network's pose (before) and the refined pose
(after) are scored.

Splits (``--split``): ``test`` uses the root whole (the papers' test folder), ``val`` the
entries with ``i % 5 == 0`` of the root's sorted order (the papers' validation split of a
training folder), ``all`` every entry; ``real_only`` then drops synthetic scenes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from binpose.errors import DataRootError, ScanFormatError
from binpose.evaluation.tables import Cell, summarize_errors
from binpose.jsontypes import JsonDict
from binpose.pose import Pose, RefineMode
from binpose.scans import read_scan
from binpose.scans.splits import make_splits

if TYPE_CHECKING:
    from binpose.frames import OutputFrame
    from binpose.predictor import Predictor
    from binpose.refine.bin_model import BinModel
    from binpose.scans.discovery import ScanEntry
    from binpose.scans.types import Scan

    Entry = ScanEntry | str | Path
    """A scan to evaluate: a discovered entry or an annotation path."""

__all__ = [
    "SPLIT_CHOICES",
    "CheckpointEvaluation",
    "ScanResult",
    "SkippedScan",
    "entry_path",
    "evaluate_checkpoints",
    "evaluate_predictors",
    "select_entries",
]

SPLIT_CHOICES = ("test", "val", "all")


def select_entries(
    root: str | Path, split: str = "test", real_only: bool = False
) -> list[ScanEntry]:
    """The annotated scans of ``root`` that a split holds (see the module docstring).

    Returns:
        A list of :class:`binpose.scans.discovery.ScanEntry` in the root's sorted order.

    Raises:
        DataRootError: a missing root, or no annotated scan in the chosen split.
    """

    if split not in SPLIT_CHOICES:
        raise ValueError(f"split must be one of {SPLIT_CHOICES}, got {split!r}")
    if split == "val":
        entries = make_splits(root, real_only=real_only).val
    else:
        entries = make_splits((), test_roots=root, real_only=real_only).test
    if not entries:
        what = "real " if real_only else ""
        raise DataRootError(
            f"{root}: no annotated {what}scans in split {split!r} "
            "(expected <root>/<scene>/scan_NNN.txt with scan_NNN_positions.exr)"
        )
    return entries


def entry_path(entry: Entry) -> Path:
    """The annotation file of an entry: a :class:`~binpose.scans.discovery.ScanEntry`'s
    ``txt_path``, or the path itself."""
    return Path(entry) if isinstance(entry, str | Path) else entry.txt_path


@dataclass
class ScanResult:
    """One scan's errors for one checkpoint.

    Attributes:
        path: the annotation file.
        scene: the scene folder's name.
        synthetic: whether the scene is synthetic.
        rot_err_deg: symmetry-aware rotation error of the network's pose, degrees.
        t_err_mm: translation error of the network's pose, mm.
        confidence: the final pose's calibrated confidence in [0, 1] (after ICP when ICP
            ran, else the network's pose).
        verified: whether the final pose is marked verified.
        ambiguous: whether the scan left a direction of the final pose free (None: not
            verified against the scan).
        free_directions: those directions (``x``, ``y``, ``z``, ``yaw90``).
        unverified_reason: why the final pose is not verified ("" when it is).
        timing_ms: the Pose's timing (preprocess, inference, refine, total), ms.
        icp_rot_err_deg / icp_t_err_mm: the errors after ICP (None without ICP).
        icp_accepted / icp_fitness / icp_rmse_mm: ICP's decision and fit (None without).
        diameter_mm: the bin model's diameter (BOP's: its largest extent), mm.
        add_s_mm / mssd_mm: BOP's ADD-S and MSSD of the network's pose, mm
            (:func:`binpose.metrics.add_s_mm`, :func:`binpose.metrics.mssd_mm`).
        icp_add_s_mm / icp_mssd_mm: the same after ICP (None without).
        pose_out: the final pose in the output frame (``frame units`` and 16 numbers of
            the 4x4 transform, row-major), or "" when no output frame was asked for.
        bin: the name of the bin the final pose aligns (``--bin``; ``scene`` for the
            scene's ``bin.stl``).
        fill_level / fill_empty / fill_overfilled: the fill of the refined pose
            (:mod:`binpose.bins.fill`; None without ICP or when unknown).
    """

    path: str
    scene: str
    synthetic: bool
    rot_err_deg: float
    t_err_mm: float
    confidence: float = math.nan
    verified: bool = False
    ambiguous: bool | None = None
    free_directions: tuple[str, ...] = ()
    unverified_reason: str = ""
    timing_ms: dict[str, float] = field(default_factory=dict)
    bin: str = ""
    fill_level: float | None = None
    fill_empty: bool | None = None
    fill_overfilled: bool | None = None
    icp_rot_err_deg: float | None = None
    icp_t_err_mm: float | None = None
    icp_accepted: bool | None = None
    icp_fitness: float | None = None
    icp_rmse_mm: float | None = None
    diameter_mm: float = math.nan
    add_s_mm: float = math.nan
    mssd_mm: float = math.nan
    icp_add_s_mm: float | None = None
    icp_mssd_mm: float | None = None
    pose_out: str = ""


@dataclass(frozen=True)
class SkippedScan:
    """A scan left out of an evaluation, and why.

    Attributes:
        path: the annotation file (or the entry's path).
        reason: the problem, as the reader or the Predictor's point check put it.
    """

    path: str
    reason: str


@dataclass
class CheckpointEvaluation:
    """All per-scan results of one checkpoint, the scans it skipped, and their summaries."""

    checkpoint: str
    config_id: int
    config_name: str
    representation: str
    loss: str
    fingerprint: str
    refine: RefineMode
    threshold: float | None = None
    results: list[ScanResult] = field(default_factory=list)
    skipped: list[SkippedScan] = field(default_factory=list)

    def rot_errors(self, icp: bool = False) -> np.ndarray:
        """(N,) rotation errors, degrees (after ICP when ``icp``)."""
        key = "icp_rot_err_deg" if icp else "rot_err_deg"
        return np.array([getattr(r, key) for r in self.results], dtype=np.float64)

    def t_errors(self, icp: bool = False) -> np.ndarray:
        """(N,) translation errors, mm (after ICP when ``icp``)."""
        key = "icp_t_err_mm" if icp else "t_err_mm"
        return np.array([getattr(r, key) for r in self.results], dtype=np.float64)

    @property
    def has_icp(self) -> bool:
        return self.refine == "icp" and bool(self.results)

    def final_rot_errors(self) -> np.ndarray:
        """(N,) rotation errors of the final poses (after ICP when it ran), degrees."""
        return self.rot_errors(icp=self.has_icp)

    def verification_summary(self) -> dict[str, float]:
        """Of the final poses: the share verified, and how accurate each group is.

        Returns:
            ``verified_share``, ``verified_lt2`` / ``verified_lt5`` (shares of the verified
            poses under 2 / 5 degrees; NaN when none is verified), ``unverified_lt5``
            (NaN when all are), ``n_verified`` and ``final_lt2`` / ``final_lt5`` (all poses).
        """
        err = self.final_rot_errors()
        ver = np.array([bool(r.verified) for r in self.results], dtype=bool)

        def share(mask: np.ndarray, limit: float) -> float:
            return float((err[mask] < limit).mean()) if mask.any() else math.nan

        return {
            "n_verified": int(ver.sum()),
            "verified_share": float(ver.mean()) if len(ver) else math.nan,
            "verified_lt2": share(ver, 2.0),
            "verified_lt5": share(ver, 5.0),
            "unverified_lt5": share(~ver, 5.0),
            "final_lt2": share(np.ones_like(ver), 2.0),
            "final_lt5": share(np.ones_like(ver), 5.0),
        }

    def bop_summary(self, icp: bool = False) -> dict[str, float]:
        """BOP's pose errors of the network's poses (or after ICP): ADD-S mean and median
        (mm), the share with ADD-S < 10 % of the diameter, MSSD mean and median (mm), and
        AR_MSSD (recall averaged over 5 %..50 % of the diameter)."""
        if icp and not self.has_icp:
            raise ValueError(f"{self.checkpoint} was evaluated without ICP")
        pre = "icp_" if icp else ""
        add = np.array([getattr(r, pre + "add_s_mm") for r in self.results], dtype=np.float64)
        mssd = np.array([getattr(r, pre + "mssd_mm") for r in self.results], dtype=np.float64)
        diam = np.array([r.diameter_mm for r in self.results], dtype=np.float64)
        if not len(add):
            return {}
        from binpose.metrics import ar_mssd

        return {
            "add_s_mean_mm": float(np.mean(add)),
            "add_s_median_mm": float(np.median(add)),
            "add_s_lt10pct": float(np.mean(add < 0.1 * diam)),
            "mssd_mean_mm": float(np.mean(mssd)),
            "mssd_median_mm": float(np.median(mssd)),
            "ar_mssd": ar_mssd(mssd / diam, 1.0),
        }

    def summary(self, icp: bool = False) -> dict[str, float]:
        """Mean, median, mAA(5/10/20°) and translation mean/median (see summarize_errors)."""
        if icp and not self.has_icp:
            raise ValueError(f"{self.checkpoint} was evaluated without ICP")
        return summarize_errors(self.rot_errors(icp), self.t_errors(icp))

    def table_row(self, icp: bool = False) -> dict[str, Cell]:
        """A row for :func:`binpose.evaluation.tables.format_markdown_table`."""
        return {
            "id": self.config_id,
            "representation": self.representation,
            "loss": self.loss,
            **self.summary(icp),
        }

    def to_dict(self) -> JsonDict:
        """The JSON object of ``binpose evaluate --json``: network numbers at the top level,
        after-ICP numbers under ``"icp"`` (None without ICP)."""
        d: JsonDict = {
            "checkpoint": self.checkpoint,
            "config": self.config_name,
            "id": self.config_id,
            "representation": self.representation,
            "loss": self.loss,
            "fingerprint": self.fingerprint,
            **self.summary(),
            "refine": self.refine,
            "icp": None,
            "skipped": [{"path": k.path, "reason": k.reason} for k in self.skipped],
        }
        times = [r.timing_ms for r in self.results if r.timing_ms]
        if times:
            d["timing_ms_mean"] = {k: float(np.mean([t[k] for t in times])) for k in times[0]}
        if self.has_icp:
            icp = self.summary(icp=True)
            icp["accepted_rate"] = float(np.mean([bool(r.icp_accepted) for r in self.results]))
            d["icp"] = icp
        if self.results:
            d["verification"] = self.verification_summary()
            d["bop"] = self.bop_summary()
            if self.has_icp:
                d["icp"]["bop"] = self.bop_summary(icp=True)
        return d


class _ModelPoints:
    """Per bin model (cached): ADD-S sample points, MSSD vertices, diameter (mm)."""

    def __init__(self) -> None:
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, float, BinModel]] = {}

    def __call__(self, model: BinModel) -> tuple[np.ndarray, np.ndarray, float]:
        from binpose.metrics import model_diameter_mm
        from binpose.refine.bin_model import sample_bin_model

        hit = self._cache.get(id(model))
        if hit is None or hit[3] is not model:
            vertices = np.unique(model.vertices, axis=0)
            points, _ = sample_bin_model(model, 2000, seed=0)
            hit = (points, vertices, model_diameter_mm(vertices), model)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[id(model)] = hit
        return hit[0], hit[1], hit[2]


def _bop_errors(
    estimate: Pose,
    truth: Pose,
    points: np.ndarray,
    vertices: np.ndarray,
    surface: tuple[np.ndarray, np.ndarray],
) -> tuple[float, float]:
    """BOP's ``(ADD-S, MSSD)`` of ``estimate`` against ``truth`` (mm), under the
    estimate's symmetry group."""
    from binpose.metrics import add_s_mm, mssd_mm

    R, t = estimate.R_cam_bin, estimate.t_cam_bin_mm
    R_gt, t_gt = truth.R_cam_bin, truth.t_cam_bin_mm
    return (
        add_s_mm(R, t, R_gt, t_gt, points, surface=surface),
        mssd_mm(R, t, R_gt, t_gt, vertices, estimate.symmetry),
    )


def evaluate_predictors(
    predictors: Sequence[Predictor],
    entries: Sequence[Entry],
    refine: RefineMode = "none",
    batch_size: int = 8,
    progress: bool = True,
    read: Callable[[Entry], Scan] | None = None,
    skip_bad: bool = False,
    output_frame: OutputFrame | None = None,
    on_pose: Callable[[Predictor, Scan, Pose], None] | None = None,
) -> list[CheckpointEvaluation]:
    """Predict every entry with every predictor and score it against its annotation.

    A bad scan is one that cannot be read (:class:`~binpose.errors.ScanFormatError`: a
    corrupt EXR, a malformed annotation, ...), has no annotation, or has too few valid
    points for a pose (:func:`binpose.predictor.check_enough_points`). By default the first
    one stops the evaluation; with ``skip_bad`` it is left out of every checkpoint's
    numbers and listed in :attr:`CheckpointEvaluation.skipped` instead.

    Args:
        predictors: :class:`binpose.predictor.Predictor` s (one per checkpoint).
        entries: scan entries (:class:`~binpose.scans.discovery.ScanEntry`) or paths.
        refine: ``"none"`` or ``"icp"`` (then both before and after ICP are scored).
        batch_size: scans per forward pass.
        progress: show a tqdm progress bar (on stderr).
        read: how to load an entry (default: :func:`binpose.scans.read_scan` of its path).
        skip_bad: skip and list bad scans instead of raising.
        output_frame: a :class:`binpose.frames.OutputFrame`: each final pose is also kept
            in that frame and unit (``ScanResult.pose_out``, per_scan.csv's ``pose_out``).
        on_pose: called as ``on_pose(predictor, scan, pose)`` for every final pose (e.g.
            to collect BOP result rows).

    Returns:
        One :class:`CheckpointEvaluation` per predictor, results in entry order.

    Raises:
        ScanFormatError: (without ``skip_bad``) the first bad scan.
    """
    from tqdm import tqdm

    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    read = read or (lambda e: read_scan(entry_path(e)))
    model_points = _ModelPoints()
    evals = [_new_evaluation(p, refine) for p in predictors]
    bar = tqdm(
        total=len(entries) * len(predictors),
        desc="evaluate",
        unit="scan",
        disable=not progress,
        leave=False,
    )
    try:
        for start in range(0, len(entries), batch_size):
            batch = entries[start : start + batch_size]
            scans = _read_batch(batch, read, evals, skip_bad)
            bar.update((len(batch) - len(scans)) * len(predictors))
            if not scans:
                continue
            for p, ev in zip(predictors, evals, strict=True):
                poses = p.predict_batch(scans, refine=refine)
                for scan, pose in zip(scans, poses, strict=True):
                    ev.results.append(
                        _score_pose(p, scan, pose, refine, model_points, output_frame)
                    )
                    if on_pose is not None:
                        on_pose(p, scan, pose)
                    bar.update(1)
    finally:
        bar.close()
    return evals


def _new_evaluation(p: Predictor, refine: RefineMode) -> CheckpointEvaluation:
    """The empty :class:`CheckpointEvaluation` of one predictor."""
    return CheckpointEvaluation(
        checkpoint=str(p.checkpoint.path),
        config_id=int(p.config.id),
        config_name=str(p.config.name),
        representation=str(p.config.representation.label),
        loss=str(p.config.loss_label),
        fingerprint=str(p.checkpoint.fingerprint),
        refine=refine,
        threshold=None if p.calibration is None else float(p.calibration.threshold),
    )


def _read_batch(
    batch: Sequence[Entry],
    read: Callable[[Entry], Scan],
    evals: Sequence[CheckpointEvaluation],
    skip_bad: bool,
) -> list[Scan]:
    """Read a batch of entries; a bad one raises, or (``skip_bad``) is listed and left out."""
    from binpose.predictor import check_enough_points

    scans = []
    for entry in batch:
        try:
            scan = read(entry)
            if scan.T_cam_bin is None:
                raise ScanFormatError(scan.path, "no annotation to evaluate against")
            check_enough_points(scan)
        except ScanFormatError as exc:
            if not skip_bad:
                raise
            where = entry_path(entry)
            # name the file at fault where it is not the annotation (an EXR, a PNG)
            at = exc.path
            reason = exc.message if at in (None, where) else f"{at.name}: {exc.message}"
            for ev in evals:
                ev.skipped.append(SkippedScan(str(where), reason))
            continue
        scans.append(scan)
    return scans


def _score_pose(
    p: Predictor,
    scan: Scan,
    pose: Pose,
    refine: RefineMode,
    model_points: _ModelPoints,
    output_frame: OutputFrame | None,
) -> ScanResult:
    """One scan's :class:`ScanResult`: the network's and (with ICP) the final pose's errors
    against the annotated pose, BOP's errors, the confidence, the output-frame pose."""
    assert scan.T_cam_bin is not None  # checked when read
    truth = Pose.from_transform(scan.T_cam_bin, "annotation", symmetry=p.symmetry)
    network = pose.network_pose
    err = network.errors_to(truth)
    res = ScanResult(
        path=str(scan.path),
        scene=Path(scan.path).parent.name,
        synthetic=bool(scan.synthetic),
        rot_err_deg=err.rotation_deg,
        t_err_mm=err.translation_mm,
        confidence=float(pose.confidence if pose.confidence is not None else math.nan),
        verified=bool(pose.verified),
        ambiguous=pose.ambiguous,
        free_directions=tuple(pose.free_directions),
        unverified_reason=pose.unverified_reason or "",
        timing_ms=dict(pose.timing_ms),
        bin=str((pose.bin or {}).get("name", "")),
    )
    if pose.fill is not None:
        res.fill_level = pose.fill["level"]
        res.fill_empty, res.fill_overfilled = pose.fill["empty"], pose.fill["overfilled"]
    bin_model = p.bin_model_for(scan)  # the scene's own mesh: the truth's, for the errors
    pts, verts, res.diameter_mm = model_points(bin_model)
    surface = (bin_model.vertices, bin_model.triangles)
    res.add_s_mm, res.mssd_mm = _bop_errors(network, truth, pts, verts, surface)
    if output_frame is not None:
        res.pose_out = output_frame.csv_cell(pose.T_cam_bin)
    if refine == "icp":
        res.icp_add_s_mm, res.icp_mssd_mm = _bop_errors(pose, truth, pts, verts, surface)
        icp = pose.errors_to(truth)
        res.icp_rot_err_deg, res.icp_t_err_mm = icp.rotation_deg, icp.translation_mm
        fit = None if pose.refinement is None else pose.refinement.chosen.fit
        res.icp_accepted = bool(pose.refined)
        res.icp_fitness = None if fit is None else fit.fitness
        res.icp_rmse_mm = None if fit is None else fit.rmse_mm
    return res


def evaluate_checkpoints(
    checkpoints: Sequence[str | Path],
    entries: Sequence[Entry],
    refine: RefineMode = "none",
    device: str = "cpu",
    batch_size: int = 8,
    progress: bool = True,
    skip_bad: bool = False,
    output_frame: OutputFrame | None = None,
    on_pose: Callable[[Predictor, Scan, Pose], None] | None = None,
    z_range_mm: tuple[float, float] | None = None,
    bin_decode: str | None = None,
    configure: Callable[[Predictor], object] | None = None,
) -> list[CheckpointEvaluation]:
    """Load each checkpoint into a Predictor and run :func:`evaluate_predictors`, reading
    every scan with the working range ``z_range_mm`` (None: the PhoXi range); binned heads
    decode ``bin_decode`` (``soft``/``argmax``; None: as each checkpoint trained);
    ``configure`` is called on each Predictor before any scan (``--bin``, ``--roi``).

    Raises:
        CheckpointError: a missing or corrupt checkpoint (before any scan is read).
    """
    from binpose.predictor import Predictor

    predictors = [
        Predictor.from_checkpoint(c, device=device, bin_decode=bin_decode) for c in checkpoints
    ]
    for predictor in predictors:
        if configure is not None:
            configure(predictor)

    return evaluate_predictors(
        predictors,
        entries,
        refine,
        batch_size,
        progress,
        read=lambda e: read_scan(entry_path(e), z_range_mm=z_range_mm),
        skip_bad=skip_bad,
        output_frame=output_frame,
        on_pose=on_pose,
    )


# -- reports -------------------------------------------------------------------------------
