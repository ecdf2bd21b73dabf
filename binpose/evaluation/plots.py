"""Accuracy curves: the share of scans with an error below a threshold, log x-axis.

matplotlib with the non-interactive ``Agg`` backend (no display needed); imported inside
the function so that importing this module stays cheap. The PNG is written atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from binpose._deps import require
from binpose.io_utils import atomic_path

__all__ = [
    "ROTATION_THRESHOLDS_DEG",
    "TRANSLATION_THRESHOLDS_MM",
    "Curve",
    "RiskCurve",
    "plot_accuracy_curves",
    "plot_risk_coverage",
    "risk_coverage",
]

ROTATION_THRESHOLDS_DEG = np.geomspace(0.1, 180.0, 200)
"""Thresholds of the rotation curve, degrees (log-spaced)."""

TRANSLATION_THRESHOLDS_MM = np.geomspace(0.5, 1000.0, 200)
"""Thresholds of the translation curve, mm (log-spaced)."""


def _figure_class() -> Any:
    """matplotlib's ``Figure`` with the non-interactive Agg backend (the viz extra)."""

    require("matplotlib", "plotting")
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    return Figure


@dataclass(frozen=True)
class Curve:
    """The errors behind one line of the plot.

    Attributes:
        label: legend text (e.g. ``"18 GS 6D e_RE"``).
        rot_err_deg: (N,) rotation errors, degrees.
        t_err_mm: (N,) translation errors, mm, or None.
        dashed: draw dashed (used for the after-ICP curves).
        color: a matplotlib colour (e.g. ``"C0"``); None picks by position. Give a
            checkpoint's network and after-ICP curves the same colour.
    """

    label: str
    rot_err_deg: np.ndarray
    t_err_mm: np.ndarray | None = None
    dashed: bool = False
    color: str | None = None


def plot_accuracy_curves(curves: Sequence[Curve], path: str | Path, title: str = "") -> Path:
    """Plot rotation (and, where given, translation) accuracy curves to a PNG.

    Each curve is :func:`binpose.metrics.accuracy_curve` of its errors: the fraction of
    scans with an error strictly below each threshold, against the threshold on a log axis.

    Args:
        curves: the lines to draw.
        path: the PNG to write.
        title: figure title.

    Returns:
        The path written.
    """
    if not curves:
        raise ValueError("plot_accuracy_curves needs at least one curve")
    Figure = _figure_class()

    from binpose.metrics import accuracy_curve

    with_t = any(c.t_err_mm is not None for c in curves)
    fig = Figure(figsize=(12 if with_t else 6.5, 4.5), layout="constrained")
    axes = fig.subplots(1, 2 if with_t else 1, squeeze=False)[0]
    panels = [(axes[0], "rotation error threshold (°)", ROTATION_THRESHOLDS_DEG, "rot")]
    if with_t:
        panels.append((axes[1], "translation error threshold (mm)", TRANSLATION_THRESHOLDS_MM, "t"))
    for ax, xlabel, thresholds, which in panels:
        for i, c in enumerate(curves):
            err = c.rot_err_deg if which == "rot" else c.t_err_mm
            if err is None:
                continue
            y = np.asarray(accuracy_curve(np.asarray(err, dtype=np.float64), thresholds))
            ax.plot(
                thresholds,
                y,
                label=c.label,
                linestyle="--" if c.dashed else "-",
                color=c.color or f"C{i % 10}",
            )
        ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("share of scans below threshold")
        ax.set_ylim(0.0, 1.02)
        ax.grid(True, which="both", alpha=0.3)
    for v in (5, 10, 20):
        axes[0].axvline(v, color="0.6", linewidth=0.8, linestyle=":")
    axes[0].legend(fontsize="small", loc="upper left")
    if title:
        fig.suptitle(title)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return path


@dataclass(frozen=True)
class RiskCurve:
    """The final poses behind one line of the risk-coverage plot.

    Attributes:
        label: legend text.
        confidence: (N,) confidences in [0, 1].
        rot_err_deg: (N,) rotation errors of the final poses, degrees.
        threshold: the verified threshold (marked on the line), or None.
        color: a matplotlib colour, or None.
    """

    label: str
    confidence: np.ndarray
    rot_err_deg: np.ndarray
    threshold: float | None = None
    color: str | None = None


def risk_coverage(confidence: np.ndarray, wrong: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coverage and risk when the poses are kept most confident first.

    Args:
        confidence: (N,) confidences.
        wrong: (N,) bool, whether each pose is wrong.

    Returns:
        ``(coverage, risk)``: (N,) share of poses kept (k / N, k = 1..N) and (N,) share of
        wrong poses among the k kept.
    """
    c = np.asarray(confidence, dtype=np.float64).reshape(-1)
    w = np.asarray(wrong, dtype=bool).reshape(-1)
    order = np.argsort(-c, kind="stable")
    k = np.arange(1, len(c) + 1)
    return k / len(c), np.cumsum(w[order]) / k


def plot_risk_coverage(
    curves: Sequence[RiskCurve], path: str | Path, wrong_deg: float = 5.0, title: str = ""
) -> Path:
    """Risk (share of kept poses off by >= ``wrong_deg``) against coverage, per curve.

    The poses are sorted by confidence, most confident first; a point (x, y) says: keeping
    the most confident share x of the poses, a share y of them is wrong. A good confidence
    keeps the line at 0 far to the right. The dot marks the verified threshold.

    Args:
        curves: the lines to draw.
        path: the PNG to write (atomically).
        wrong_deg: a pose is wrong from this rotation error on (degrees).
        title: figure title.

    Returns:
        The path written.
    """
    if not curves:
        raise ValueError("plot_risk_coverage needs at least one curve")
    Figure = _figure_class()

    fig = Figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.subplots()
    for i, c in enumerate(curves):
        color = c.color or f"C{i % 10}"
        err = np.asarray(c.rot_err_deg, dtype=np.float64)
        conf = np.asarray(c.confidence, dtype=np.float64)
        cov, risk = risk_coverage(conf, err >= wrong_deg)
        ax.plot(cov, 100.0 * risk, color=color, label=c.label)
        if c.threshold is not None:
            kept = conf >= c.threshold
            if kept.any():
                x = float(kept.mean())
                y = 100.0 * float((err[kept] >= wrong_deg).mean())
                ax.plot([x], [y], "o", color=color)
                ax.annotate(
                    f"verified {x:.0%}",
                    (x, y),
                    textcoords="offset points",
                    xytext=(-70 if x > 0.8 else 4, 6),
                    fontsize="small",
                    color=color,
                )
    ax.set_xlabel("coverage: share of poses kept, most confident first")
    ax.set_ylabel(f"risk: % of kept poses off by >= {wrong_deg:g}°")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", loc="upper left")
    if title:
        fig.suptitle(title)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return path
