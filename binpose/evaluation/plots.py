"""Accuracy curves: the share of scans with an error below a threshold, log x-axis.

matplotlib with the non-interactive ``Agg`` backend (no display needed); imported inside
the function so that importing this module stays cheap. The PNG is written atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from binpose.io_utils import atomic_path

__all__ = ["ROTATION_THRESHOLDS_DEG", "TRANSLATION_THRESHOLDS_MM", "Curve", "plot_accuracy_curves"]

ROTATION_THRESHOLDS_DEG = np.geomspace(0.1, 180.0, 200)
"""Thresholds of the rotation curve, degrees (log-spaced)."""

TRANSLATION_THRESHOLDS_MM = np.geomspace(0.5, 1000.0, 200)
"""Thresholds of the translation curve, mm (log-spaced)."""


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
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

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
