"""Refine several pose hypotheses with ICP and keep the one the scan verifies best.

ICP's own cost (point-to-plane distance of the cropped points) cannot tell a bin from the
same bin turned by 90 degrees about its z axis: the rim fits either way. So refinement
here works on *hypotheses* and chooses by the verification score of
:mod:`binpose.refine.verify`, which counts the pixels where the scanner saw through a
posed model:

1. hypotheses: the network's pose ``T``, and ``T`` turned about the bin's z axis by each
   angle of :attr:`RefineConfig.yaw_turns_deg` (default 90 degrees), each with its
   symmetric twins (``R @ S`` for S in the bin's symmetry group): 4 ICP starts for a
   rectangular bin, and a fifth, robust refinement of the network's pose (Tukey kernel,
   tighter crop: :data:`ROBUST_ICP`); :attr:`RefineConfig.max_icp_runs` bounds the work;
2. every start is refined by the coarse-to-fine ICP of :class:`binpose.refine.IcpProblem`
   (one crop and voxel pyramid per scan, shared by all starts);
3. the candidates, the unrefined network pose among them, are verified and the highest
   score wins (ties go to the earlier candidate, the network's pose first), so a
   refinement that makes a good pose worse is not taken;
4. the winner's verification is completed with its margins (its score minus that of the
   same pose turned by 90 degrees, and of the pose slid along each bin axis); when a slid
   pose scores higher, the pose is searched along that axis (:func:`_slide_search`) and
   the better pose wins; then the directions the margins leave free
   (:meth:`binpose.refine.verify.PoseVerifier.with_margins`): features of the confidence
   (:mod:`binpose.refine.confidence`), and a free direction makes the pose ambiguous,
   never verified.

Frames and units: points and poses in the camera frame, mm; ``T_cam_bin`` bin -> camera.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from binpose.refine.bin_model import BinModel
from binpose.refine.detect import DetectConfig, box_hypotheses
from binpose.refine.icp import FitScore, IcpConfig, IcpProblem, symmetric_starts
from binpose.refine.verify import PoseVerifier, Verification, VerifyConfig
from binpose.symmetry import BIN_SYMMETRY, SymmetryGroup
from binpose.transforms import checked_transform, rot_z, with_rotation

__all__ = [
    "ROBUST_ICP",
    "Candidate",
    "RefineConfig",
    "Selection",
    "refine_and_select",
    "set_icp_threads",
    "verify_pose",
]


ROBUST_ICP = IcpConfig(robust_kernel_mm=30.0, crop_margin_mm=60.0)
"""The robust refinement of the network's pose: Tukey kernel 30 mm, crop margin 60 mm."""


@dataclass(frozen=True)
class RefineConfig:
    """Parameters of :func:`refine_and_select`.

    Attributes:
        icp: the ICP of every start.
        verify: the verification of every candidate.
        yaw_turns_deg: extra hypotheses, the network's pose turned about the bin's z axis
            by these angles (degrees); () refines the network's pose (and its twins) only.
        robust_icp: a second refinement of the network's own pose, with a robust (Tukey)
            kernel and a tighter crop (:data:`ROBUST_ICP`): where clutter or a neighbouring
            bin pulls the plain ICP away, it stays; None leaves it out.
        max_icp_runs: at most this many ICP starts per scan (hypotheses x symmetric twins,
            in that order: the network's own first).
        slide_search_mm: when the chosen pose slid along a bin axis scores higher, search
            along that axis this far either way (:func:`_slide_search`: a full bin's floor
            drawn onto its contents by ICP); 0 disables every slide search.
        early_stop_margin: the network's pose refined once is kept without trying the
            other hypotheses when the caller's ``accept`` verifies it and its turn and
            slide margins are all at least this (:func:`refine_and_select`); None always
            tries every hypothesis.
        box_search: when no candidate from the network's pose is verified (by the
            caller's ``accept``; always without one), hypotheses from the scan itself: the
            bin found as a box standing on a plane (:mod:`binpose.refine.detect`), every
            one verified and the best :attr:`DetectConfig.refine` refined by ICP; None
            leaves it out.
    """

    icp: IcpConfig = field(default_factory=IcpConfig)
    verify: VerifyConfig = field(default_factory=VerifyConfig)
    yaw_turns_deg: tuple[float, ...] = (90.0,)
    robust_icp: IcpConfig | None = field(default_factory=lambda: ROBUST_ICP)
    max_icp_runs: int = 8
    slide_search_mm: float = 60.0
    early_stop_margin: float | None = 0.1
    box_search: DetectConfig | None = field(default_factory=DetectConfig)

    def __post_init__(self) -> None:
        turns = tuple(float(a) for a in self.yaw_turns_deg)
        if any(not math.isfinite(a) for a in turns):
            raise ValueError(f"yaw_turns_deg must be finite, got {self.yaw_turns_deg}")
        object.__setattr__(self, "yaw_turns_deg", turns)
        if self.max_icp_runs < 0:
            raise ValueError(f"max_icp_runs must be >= 0, got {self.max_icp_runs}")
        if not (self.slide_search_mm >= 0 and math.isfinite(self.slide_search_mm)):
            raise ValueError(f"slide_search_mm must be >= 0, got {self.slide_search_mm}")
        m = self.early_stop_margin
        if m is not None and not (m >= 0 and math.isfinite(m)):
            raise ValueError(f"early_stop_margin must be >= 0 or None, got {m}")


@dataclass(frozen=True)
class Candidate:
    """One pose that was verified.

    Attributes:
        source: where it came from: ``"network"``, or ``"<hypothesis>+icp"`` with the
            hypothesis ``network``, ``yaw90`` (turned by 90 degrees), ..., and ``/twin1``
            when it started from the symmetric twin.
        T_cam_bin: (4, 4) the pose, bin -> camera, mm.
        verification: its :class:`~binpose.refine.verify.Verification`.
        fit: ICP's truncated least-squares score of the result (None for the network's).
    """

    source: str
    T_cam_bin: np.ndarray
    verification: Verification
    fit: FitScore | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "score": self.verification.score,
            "inlier_share": self.verification.inlier_share,
            "violation_share": self.verification.violation_share,
            "icp_fitness": None if self.fit is None else self.fit.fitness,
            "icp_rmse_mm": None if self.fit is None else self.fit.rmse_mm,
        }


@dataclass(frozen=True)
class Selection:
    """The outcome of :func:`refine_and_select`.

    Attributes:
        T_cam_bin: (4, 4) the chosen pose, bin -> camera, mm.
        chosen: the chosen :class:`Candidate`.
        verification: the chosen pose's verification, ``turn_margin`` filled in.
        candidates: every verified candidate, in the order they were made.
        n_points: cropped, down-sampled scan points ICP used (0: ICP did not run).
        reason: a short account of the choice.
        time_ms: wall time of refinement and verification, ms.
    """

    T_cam_bin: np.ndarray
    chosen: Candidate
    verification: Verification
    candidates: list[Candidate]
    n_points: int
    reason: str
    time_ms: float

    @property
    def refined(self) -> bool:
        """Whether an ICP result (not the network's pose) was chosen."""
        return self.chosen.source != "network"

    def to_dict(self) -> dict[str, Any]:
        """JSON-able diagnostics (without the pose itself)."""
        fit = self.chosen.fit
        return {
            "accepted": self.refined,
            "chosen": self.chosen.source,
            "reason": self.reason,
            "fitness": None if fit is None else fit.fitness,
            "rmse_mm": None if fit is None else fit.rmse_mm,
            "n_points": int(self.n_points),
            "candidates": [c.to_dict() for c in self.candidates],
            "time_ms": float(self.time_ms),
        }


def _check_scan(xyz: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xyz = np.asarray(xyz)
    valid = np.asarray(valid, dtype=bool)
    if xyz.ndim != 3 or xyz.shape[2] != 3 or valid.shape != xyz.shape[:2]:
        raise ValueError(f"need xyz (H, W, 3) and valid (H, W), got {xyz.shape}, {valid.shape}")
    return xyz, valid


def verify_pose(
    xyz: np.ndarray,
    valid: np.ndarray,
    T_cam_bin: np.ndarray,
    model: BinModel,
    config: VerifyConfig | None = None,
    symmetry: SymmetryGroup = BIN_SYMMETRY,
) -> Verification:
    """Verify one pose against its organised scan (with its margins), no refinement.

    Args:
        xyz: (H, W, 3) the scan's points, camera frame, mm.
        valid: (H, W) bool validity.
        T_cam_bin: (4, 4) the pose, bin -> camera, mm.
        model: the bin mesh (bin frame, mm).
        config: verification parameters.
        symmetry: the bin's symmetry group.
    """
    xyz, valid = _check_scan(xyz, valid)
    return PoseVerifier(xyz, valid, model, config, symmetry).verify(T_cam_bin, margins=True)


ICP_THREADS = min(4, os.cpu_count() or 1)
"""ICP starts run side by side on this many threads (the k-d tree queries release the GIL).
Each run's sums stay in its own thread, in a fixed order, so the poses do not depend on it.
A server with several inference slots gives each its share (:func:`set_icp_threads`)."""


def set_icp_threads(n: int) -> None:
    """Run at most ``n`` (>= 1) ICP starts side by side (:data:`ICP_THREADS`): a server
    running two inferences at once on two cores sets 1, so that the refinements do not
    fight the other slot's work over the cores. The poses do not depend on it."""
    global ICP_THREADS
    if int(n) < 1:
        raise ValueError(f"ICP threads must be >= 1, got {n}")
    ICP_THREADS = int(n)


def _run_all(
    problem: IcpProblem, starts: list[tuple[str, np.ndarray]]
) -> list[tuple[np.ndarray, FitScore]]:
    """``problem.run`` of every start, in the starts' order (side by side on
    :data:`ICP_THREADS` threads when there are several)."""
    if ICP_THREADS <= 1 or len(starts) <= 1:
        return [problem.run(T) for _, T in starts]
    with ThreadPoolExecutor(max_workers=min(ICP_THREADS, len(starts))) as pool:
        return list(pool.map(problem.run, [T for _, T in starts]))


def _clear_winner(
    final: Verification, margin: float | None, accept: Callable[[Verification], bool] | None
) -> bool:
    """Whether a pose with margins (``final``) settles the search: ``accept`` verifies it,
    every margin is at least ``margin`` and the slide search would not move it."""
    if accept is None or margin is None or final.slide_margins is None:
        return False
    least = min(final.turn_margin or 0.0, *final.slide_margins)
    return least >= margin and final.violation_share < 0.1 and accept(final)


def _line_search(
    verifier: PoseVerifier, T: np.ndarray, axis: int, reach_mm: float, score: float
) -> tuple[np.ndarray, Verification] | None:
    """The best-scoring pose of ``T`` (4, 4) slid along the bin's ``axis`` by up to
    ``reach_mm`` either way (10 mm steps, then 5 mm either side of the best), when it
    scores above ``score``; else None."""
    direction = T[:3, axis].copy()  # the bin's axis, camera frame

    def best_of(offsets: np.ndarray, score: float) -> tuple[float, np.ndarray, Verification] | None:
        found = None
        for d in offsets:
            S = T.copy()
            S[:3, 3] += d * direction
            v = verifier.verify(S)
            if v.score > score:
                score, found = v.score, (float(d), S, v)
        return found

    coarse = np.arange(10.0, reach_mm + 1e-9, 10.0)
    found = best_of(np.concatenate([-coarse[::-1], coarse]), score)
    if found is None:
        return None
    d, S, v = found
    fine = best_of(np.array([d - 5.0, d + 5.0]), v.score)  # the fine step around it
    _, S, v = fine or found
    return S, v


def _slide_search(
    verifier: PoseVerifier,
    best: Candidate,
    final: Verification,
    reach_mm: float,
    height_mm: float,
) -> Candidate | None:
    """A better pose along bin axes where the scan says the pose is off, or None.

    ICP can settle with the bin shifted along an axis: a full bin's floor drawn up onto a
    flat layer of contents, its rim then hanging above the real one. Two signs of it:
    a pose slid by ``slide_mm`` scores *higher* (a negative margin; searched ``reach_mm``
    either way along that axis), and many pixels seen through the posed model
    (violation share >= 0.1; searched along the bin's z up to 0.8 x its height either
    way). The best-scoring pose is returned when it beats ``best``. Costs nothing for a
    pinned-down pose that the scan does not see through.

    Args:
        verifier: the scan's verifier.
        best: the selected candidate; ``final`` its verification with margins.
        reach_mm: how far to search along a downhill axis (0 disables the search).
        height_mm: the bin's height (its model's z extent), mm.
    """
    if reach_mm <= 0 or final.slide_margins is None:
        return None
    searches = [(float(m), axis, reach_mm) for axis, m in enumerate(final.slide_margins) if m < 0]
    if final.violation_share >= 0.1 and not any(axis == 2 for _, axis, _ in searches):
        searches.append((0.0, 2, max(reach_mm, 0.8 * height_mm)))
    T, verification, moved = best.T_cam_bin.copy(), best.verification, []
    for _, axis, reach in sorted(searches):
        found = _line_search(verifier, T, axis, reach, verification.score)
        if found is not None:
            T, verification = found
            moved.append("xyz"[axis])
    if not moved:
        return None
    return Candidate(f"{best.source}+slide-{''.join(moved)}", T, verification, best.fit)


def _starts(
    T_init: np.ndarray, cfg: RefineConfig, symmetry: SymmetryGroup
) -> list[tuple[str, np.ndarray]]:
    """The named ICP starts, in order: the network's pose ``T_init`` (4, 4) and its turns
    by :attr:`RefineConfig.yaw_turns_deg`, each with its symmetric twins; at most
    :attr:`RefineConfig.max_icp_runs`."""
    hypotheses = [("network", T_init)]
    for angle in cfg.yaw_turns_deg:
        T_h = with_rotation(T_init, T_init[:3, :3] @ rot_z(math.radians(angle)))
        hypotheses.append((f"yaw{angle:g}", T_h))
    starts = []
    for name, T_h in hypotheses:
        for k, T_s in enumerate(symmetric_starts(T_h, symmetry)):
            starts.append((f"{name}+icp" + (f"/twin{k}" if k else ""), T_s))
    return starts[: cfg.max_icp_runs]


def _box_candidates(
    xyz: np.ndarray,
    valid: np.ndarray,
    T_init: np.ndarray,
    model: BinModel,
    cfg: RefineConfig,
    verifier: PoseVerifier,
) -> list[Candidate]:
    """The box hypotheses of the scan (:func:`binpose.refine.detect.box_hypotheses` with
    :attr:`RefineConfig.box_search`; ``xyz`` (H, W, 3) camera frame, mm, ``valid`` (H, W),
    ``T_init`` (4, 4) the network's pose), every one verified and the
    :attr:`DetectConfig.refine` best refined by ICP; a refined one mostly out of view
    (:attr:`DetectConfig.max_unseeable_share`) is dropped. [] without a box search."""
    detect = cfg.box_search
    if detect is None:
        return []
    hypotheses = box_hypotheses(xyz, valid, model, T_init[:3, :3], detect)
    if not hypotheses or detect.refine < 1:
        return []
    scores = [verifier.verify(T).score for _, T in hypotheses]
    order = sorted(range(len(hypotheses)), key=lambda i: (-scores[i], i))[: detect.refine]
    starts = [(f"{hypotheses[i][0]}+icp", hypotheses[i][1]) for i in order]
    problem = IcpProblem(xyz[valid], [T for _, T in starts], model, cfg.icp)
    if not problem.enough_points:
        return []
    refined = [
        Candidate(name, T_ref, verifier.verify(T_ref), fit)
        for (name, _), (T_ref, fit) in zip(starts, _run_all(problem, starts), strict=True)
    ]
    return [c for c in refined if c.verification.unseeable_share <= detect.max_unseeable_share]


def _best_of(candidates: list[Candidate]) -> Candidate:
    """The highest verification score; ties go to the earlier candidate."""
    best = candidates[0]
    for c in candidates[1:]:
        if c.verification.score > best.verification.score:
            best = c
    return best


def refine_and_select(
    xyz: np.ndarray,
    valid: np.ndarray,
    T_init: np.ndarray,
    model: BinModel,
    config: RefineConfig | None = None,
    symmetry: SymmetryGroup = BIN_SYMMETRY,
    all_margins: bool = False,
    verifier: PoseVerifier | None = None,
    accept: Callable[[Verification], bool] | None = None,
) -> Selection:
    """Refine the hypotheses around ``T_init`` and keep the best-verified pose.

    Work goes where it decides: the network's pose is refined first, and when the better
    of it and its refinement is verified by ``accept`` with every margin at least
    :attr:`RefineConfig.early_stop_margin` (a clear winner over its turned and slid
    alternatives), the other hypotheses are not tried. Otherwise every start runs, the
    twins too: on a mesh its symmetry maps onto itself a twin start lands on the same
    surface, but from other model samples, a second chance that the hard scans need.

    Args:
        xyz: (H, W, 3) the scan's points, camera frame, mm (invalid pixels ignored).
        valid: (H, W) bool validity.
        T_init: (4, 4) the network's pose ``T_cam_bin``, bin -> camera, mm.
        model: the bin mesh (bin frame, mm).
        config: hypotheses, ICP and verification parameters.
        symmetry: the bin's symmetry group (bin frame).
        all_margins: fill the margins in every candidate's verification, not only the
            winner's, and try every hypothesis (``binpose calibrate`` learns from all
            candidates).
        verifier: the :class:`PoseVerifier` of this scan and model when the caller has
            one (a :class:`~binpose.refine.context.RefineContext`); None builds it.
        accept: whether a verification (with margins) verifies the pose, e.g. the
            calibrated confidence over its threshold; None never stops early.

    Returns:
        The :class:`Selection` (the network's own pose when no ICP result verifies better).
    """
    t0 = time.perf_counter()
    cfg = config or RefineConfig()
    xyz, valid = _check_scan(xyz, valid)
    T_init = checked_transform(T_init, "T_init")
    if verifier is None:
        verifier = PoseVerifier(xyz, valid, model, cfg.verify, symmetry)

    starts = _starts(T_init, cfg, symmetry)
    robust = cfg.robust_icp is not None and len(starts) < cfg.max_icp_runs

    candidates = [Candidate("network", T_init.copy(), verifier.verify(T_init))]
    n_points = 0
    note = ""
    settled: tuple[Candidate, Verification] | None = None  # a winner with its margins

    def run(problem: IcpProblem, batch: list[tuple[str, np.ndarray]]) -> None:
        for (name, _), (T_ref, fit) in zip(batch, _run_all(problem, batch), strict=True):
            candidates.append(Candidate(name, T_ref, verifier.verify(T_ref), fit))

    if starts:
        problem = IcpProblem(xyz[valid], [T for _, T in starts], model, cfg.icp)
        n_points = problem.n_points
        if problem.enough_points:
            run(problem, starts[:1])
            if not all_margins and (len(starts) > 1 or robust):
                first = _best_of(candidates)
                settled = first, verifier.with_margins(first.verification, first.T_cam_bin)
                if _clear_winner(settled[1], cfg.early_stop_margin, accept):
                    skipped = len(starts) - 1 + int(robust)
                    note = (
                        f"; stopped early: verified with margins >= {cfg.early_stop_margin:g}, "
                        f"{skipped} more hypotheses not tried"
                    )
                    robust, starts = False, starts[:1]
            run(problem, starts[1:])
        else:
            note = f"; only {n_points} scan points near the bin (< {cfg.icp.min_points}), no ICP"
    if robust and cfg.robust_icp is not None:
        tight = IcpProblem(xyz[valid], [T_init], model, cfg.robust_icp)
        if tight.enough_points:
            T_ref, fit = tight.run(T_init)
            candidates.append(Candidate("network+icp-robust", T_ref, verifier.verify(T_ref), fit))
    if cfg.box_search is not None and accept is None:  # no verdict to wait for: always
        found = _box_candidates(xyz, valid, T_init, model, cfg, verifier)
        candidates += found
        note += f"; {len(found)} box hypotheses from the scan refined" if found else ""
    selection = _select(verifier, candidates, settled, cfg, model, all_margins, note, n_points, t0)
    if cfg.box_search is None or accept is None or accept(selection.verification):
        return selection
    # not verified: the bin found in the scan itself, next to what the network's pose gave
    found = _box_candidates(xyz, valid, T_init, model, cfg, verifier)
    if not found:
        return selection
    note += f"; not verified, so {len(found)} box hypotheses from the scan refined"
    everything = selection.candidates + found
    if _best_of(found).verification.score <= selection.chosen.verification.score:
        # none beats the pose chosen: it stays, as it was searched and judged
        reason = selection.reason + f"; {len(found)} box hypotheses from the scan scored lower"
        return dataclasses.replace(
            selection,
            candidates=everything,
            reason=reason,
            time_ms=(time.perf_counter() - t0) * 1e3,
        )
    settled = selection.chosen, selection.verification
    return _select(verifier, everything, settled, cfg, model, all_margins, note, n_points, t0)


def _select(
    verifier: PoseVerifier,
    candidates: list[Candidate],
    settled: tuple[Candidate, Verification] | None,
    cfg: RefineConfig,
    model: BinModel,
    all_margins: bool,
    note: str,
    n_points: int,
    t0: float,
) -> Selection:
    """The best-verified of ``candidates`` (the first is the network's pose), searched
    along a bin axis when the scan asks for it (:func:`_slide_search`), with its margins;
    ``settled`` is a candidate whose margins are already known, ``t0`` the
    ``perf_counter`` when the refinement began (for :attr:`Selection.time_ms`)."""
    best = _best_of(candidates)
    if settled is not None and settled[0] is best:
        final = settled[1]
    else:
        final = verifier.with_margins(best.verification, best.T_cam_bin)
    height = float(model.bounds[1, 2] - model.bounds[0, 2])
    slid = _slide_search(verifier, best, final, cfg.slide_search_mm, height)
    if slid is not None:
        candidates.append(slid)
        best, final = slid, verifier.with_margins(slid.verification, slid.T_cam_bin)
    if all_margins:  # every candidate with its margins (what calibrate learns from)
        candidates = [
            dataclasses.replace(
                c,
                verification=final
                if c is best
                else verifier.with_margins(c.verification, c.T_cam_bin),
            )
            for c in candidates
        ]
        best = next(c for c in candidates if c.source == best.source)
    net = candidates[0].verification.score
    reason = (
        f"chose {best.source} of {len(candidates)} candidates: verification score "
        f"{final.score:.3f} (network {net:.3f}; inliers {final.inlier_share:.2f}, "
        f"violations {final.violation_share:.2f}){note}"
    )
    return Selection(
        T_cam_bin=best.T_cam_bin.copy(),
        chosen=best,
        verification=final,
        candidates=candidates,
        n_points=n_points,
        reason=reason,
        time_ms=(time.perf_counter() - t0) * 1e3,
    )
