"""binpose's first ICP refinement, kept as the baseline the benchmarks compare against.

:func:`refine_pose_icp` refines the network's pose and its symmetric twin with the
coarse-to-fine point-to-plane ICP of :mod:`binpose.refine.icp` and keeps the lowest
truncated least-squares cost when it beats the initial pose's by
``IcpConfig.min_relative_gain`` (:func:`accept_refinement`). binpose itself refines with
:func:`binpose.refine.select.refine_and_select` (more hypotheses, every result verified
against the scan, the best-verified kept); ``bench/bench_verify.py`` measures one against
the other, and ``tests/refine/test_refine_icp.py`` uses this baseline to test the ICP
stages on their own.

Frames and units: points in the camera frame, mm; ``T_cam_bin`` maps bin-model
coordinates (mm) to camera coordinates (mm).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from binpose.jsontypes import JsonDict
from binpose.pose import Pose
from binpose.refine.bin_model import BinModel
from binpose.refine.icp import FitScore, IcpConfig, IcpProblem, symmetric_starts
from binpose.symmetry import BIN_SYMMETRY, SymmetryGroup
from binpose.transforms import checked_transform

__all__ = ["RefineResult", "accept_refinement", "refine_pose_icp"]


@dataclass(frozen=True)
class RefineResult:
    """The outcome of :func:`refine_pose_icp`.

    Attributes:
        T_cam_bin: (4, 4) float64, the refined pose when ``accepted``, else the initial one.
        accepted: whether the ICP result replaced the initial pose.
        initial: the initial pose's :class:`FitScore`.
        refined: the best ICP result's :class:`FitScore` (None when ICP did not run).
        symmetry_index: which symmetric start the best ICP result came from (0 = as given).
        n_points: cropped (and down-sampled) scan points ICP used.
        reason: a short human-readable account of the decision.
        time_ms: wall time of the whole refinement, ms.
        candidates: every symmetric start's ICP result, in start order.
        symmetry: the symmetry group the starts came from (and :attr:`pose` is measured
            under).
    """

    T_cam_bin: np.ndarray
    accepted: bool
    initial: FitScore | None
    refined: FitScore | None = None
    symmetry_index: int = 0
    n_points: int = 0
    reason: str = ""
    time_ms: float = 0.0
    candidates: list[FitScore] = field(default_factory=list)
    symmetry: SymmetryGroup = BIN_SYMMETRY

    @property
    def pose(self) -> Pose:
        """The returned pose as a :class:`~binpose.pose.Pose`: source ``"icp"`` and
        ``refined`` when ``accepted``, else ``"initial"`` (the pose given)."""
        return Pose.from_transform(
            self.T_cam_bin,
            "icp" if self.accepted else "initial",
            refined=self.accepted,
            symmetry=self.symmetry,
        )

    @property
    def fitness(self) -> float | None:
        """Fitness of the returned pose."""
        s = self.refined if self.accepted else self.initial
        return None if s is None else s.fitness

    @property
    def rmse_mm(self) -> float | None:
        """Inlier RMSE of the returned pose (mm)."""
        s = self.refined if self.accepted else self.initial
        return None if s is None else s.rmse_mm

    def to_dict(self) -> JsonDict:
        """JSON-able diagnostics (without the pose itself)."""
        return {
            "accepted": bool(self.accepted),
            "reason": self.reason,
            "fitness": self.fitness,
            "rmse_mm": self.rmse_mm,
            "initial": None if self.initial is None else asdict(self.initial),
            "refined": None if self.refined is None else asdict(self.refined),
            "symmetry_index": int(self.symmetry_index),
            "n_points": int(self.n_points),
            "time_ms": float(self.time_ms),
        }


def accept_refinement(initial: FitScore, refined: FitScore, min_relative_gain: float) -> bool:
    """The acceptance rule: the refined truncated least-squares cost must be lower.

    Args:
        initial: score of the initial pose.
        refined: score of the ICP result, at the same ``tau`` on the same points.
        min_relative_gain: required relative drop of the cost, in [0, 1).

    Returns:
        True when ``refined.cost_mm2 < initial.cost_mm2 * (1 - min_relative_gain)``.
    """
    if not np.isclose(initial.tau_mm, refined.tau_mm):
        raise ValueError(f"scores at different tau: {initial.tau_mm} vs {refined.tau_mm}")
    return bool(refined.cost_mm2 < initial.cost_mm2 * (1.0 - min_relative_gain))


def refine_pose_icp(
    points_cam: np.ndarray,
    T_init: np.ndarray,
    model: BinModel,
    config: IcpConfig | None = None,
    symmetry: SymmetryGroup = BIN_SYMMETRY,
) -> RefineResult:
    """Refine a bin pose with coarse-to-fine point-to-plane ICP, symmetry-aware.

    Args:
        points_cam: (N, 3) valid scan points, camera frame, mm (e.g. ``scan.xyz[scan.valid]``).
        T_init: (4, 4) initial pose ``T_cam_bin`` (bin -> camera, mm), e.g. the network's.
        model: the bin model (mesh in the bin frame, mm).
        config: ICP parameters (defaults: :class:`IcpConfig`).
        symmetry: the bin's symmetry group; ICP starts from ``R @ S`` for each element.

    Returns:
        A :class:`RefineResult`: the refined pose when it lowers the fit cost, otherwise the
        initial pose, with fitness / RMSE / cost before and after.
    """
    t0 = time.perf_counter()
    cfg = config or IcpConfig()
    T_init = checked_transform(T_init, "T_init")

    def done(**kw: Any) -> RefineResult:
        return RefineResult(time_ms=(time.perf_counter() - t0) * 1e3, symmetry=symmetry, **kw)

    starts = symmetric_starts(T_init, symmetry)
    problem = IcpProblem(points_cam, starts, model, cfg)
    n = problem.n_points
    if not problem.enough_points:
        return done(
            T_cam_bin=T_init.copy(),
            accepted=False,
            initial=None,
            n_points=n,
            reason=f"only {n} scan points near the bin (< {cfg.min_points}); ICP not run",
        )
    initial = problem.score(T_init)
    best: tuple[FitScore, np.ndarray, int] | None = None
    candidates: list[FitScore] = []
    for k, T_start in enumerate(starts):
        T_ref, score = problem.run(T_start)
        candidates.append(score)
        if best is None or score.cost_mm2 < best[0].cost_mm2:
            best = (score, T_ref, k)

    assert best is not None
    score, T_ref, k = best
    if accept_refinement(initial, score, cfg.min_relative_gain):
        return done(
            T_cam_bin=T_ref,
            accepted=True,
            initial=initial,
            refined=score,
            symmetry_index=k,
            n_points=n,
            reason=(
                f"accepted: cost {initial.cost_mm2:.1f} -> {score.cost_mm2:.1f} mm² "
                f"(fitness {initial.fitness:.3f} -> {score.fitness:.3f}, "
                f"rmse {initial.rmse_mm:.2f} -> {score.rmse_mm:.2f} mm)"
            ),
            candidates=candidates,
        )
    return done(
        T_cam_bin=T_init.copy(),
        accepted=False,
        initial=initial,
        refined=score,
        symmetry_index=k,
        n_points=n,
        reason=(
            f"rejected: ICP cost {score.cost_mm2:.1f} mm² does not improve on the initial "
            f"{initial.cost_mm2:.1f} mm² by {cfg.min_relative_gain:.0%}"
        ),
        candidates=candidates,
    )
