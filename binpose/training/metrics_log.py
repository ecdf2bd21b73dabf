"""Per-epoch training logs: ``metrics.csv`` and ``curves.png`` (as the paper's figure).

Both are rewritten whole (atomically) after every epoch from the run's history, so after a
resume they hold the full run, and an interrupted write never leaves half a file.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from binpose._deps import optional
from binpose.io_utils import atomic_path, atomic_write_text
from binpose.jsontypes import JsonDict

__all__ = ["CSV_COLUMNS", "plot_curves", "read_metrics_csv", "write_metrics_csv"]

CSV_COLUMNS = (
    "epoch",
    "train_loss",
    "train_rot_loss",
    "train_t_loss",
    "train_rot_mean_deg",
    "val_loss",
    "val_rot_mean_deg",
    "val_rot_median_deg",
    "val_maa5",
    "val_maa10",
    "val_maa20",
    "val_t_mean_mm",
    "val_t_median_mm",
    "lr",
    "seconds",
    "train_images_per_s",
    "best",
)
"""Columns of ``metrics.csv``: errors in degrees / mm, mAA as fractions, ``best`` 0/1 (the
epoch improved on the run's selection criterion, ``val_rot_mean_deg`` or ``val_loss``, the
training loss on the validation set)."""


def _fmt(v: object) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def write_metrics_csv(path: str | Path, history: Sequence[JsonDict]) -> None:
    """Write one row per epoch (columns :data:`CSV_COLUMNS`; empty = not measured)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for row in history:
        w.writerow([_fmt(row.get(c)) for c in CSV_COLUMNS])
    atomic_write_text(path, buf.getvalue())


def read_metrics_csv(path: str | Path) -> list[dict[str, float | int | None]]:
    """Parse ``metrics.csv`` back (numbers as float, ``epoch``/``best`` as int)."""
    rows = []
    with open(path, newline="", encoding="utf-8") as fh:
        for raw in csv.DictReader(fh):
            row: dict[str, float | int | None] = {}
            for k, v in raw.items():
                if v == "":
                    row[k] = None
                elif k in ("epoch", "best"):
                    row[k] = int(v)
                else:
                    row[k] = float(v)
            rows.append(row)
    return rows


def plot_curves(path: str | Path, history: Sequence[JsonDict], title: str = "") -> None:
    """Train and validation rotation error (mean, degrees) per epoch; translation beside.

    Uses matplotlib's Agg backend (no display needed). Without matplotlib (the viz extra)
    it draws nothing and says so once on stderr: training does not need the plot.
    """

    if optional("matplotlib", "plotting", note=f"not drawing {Path(path).name}") is None:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import ticker

    epochs = [r["epoch"] for r in history]
    has_t = any(r.get("val_t_mean_mm") is not None for r in history)
    fig, axes = plt.subplots(1, 2 if has_t else 1, figsize=(10 if has_t else 6, 4), squeeze=False)
    ax = axes[0][0]
    ax.plot(epochs, [r.get("train_rot_mean_deg") for r in history], label="train", marker=".")
    ax.plot(epochs, [r.get("val_rot_mean_deg") for r in history], label="validation", marker=".")
    best = [r["epoch"] for r in history if r.get("best")]
    if best:
        b = best[-1]
        bv = next(r["val_rot_mean_deg"] for r in history if r["epoch"] == b)
        ax.scatter([b], [bv], color="red", zorder=3, label=f"best (epoch {b})")
    ax.set_xlabel("epoch")
    ax.set_ylabel("mean rotation error (deg, symmetry-aware)")
    _log_axes(ax, ticker)
    ax.legend()
    ax.set_title(title or "rotation error")
    if has_t:
        ax2 = axes[0][1]
        ax2.plot(epochs, [r.get("val_t_mean_mm") for r in history], label="validation mean")
        ax2.plot(epochs, [r.get("val_t_median_mm") for r in history], label="validation median")
        ax2.set_xlabel("epoch")
        ax2.set_ylabel("translation error (mm)")
        ax2.xaxis.set_major_locator(ticker.MaxNLocator(integer=True))
        ax2.grid(True, alpha=0.3)
        ax2.legend()
        ax2.set_title("translation error")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def _log_axes(ax: Any, ticker: Any) -> None:
    """Log y axis labelled 1, 2, 5, 10, 20, ... in plain numbers; integer epochs on x."""
    ax.set_yscale("log")
    ax.yaxis.set_major_locator(ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(ticker.NullFormatter())
    ax.xaxis.set_major_locator(ticker.MaxNLocator(integer=True))
    ax.grid(True, which="major", alpha=0.3)
