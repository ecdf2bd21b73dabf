"""Figures of the benchmark (matplotlib, Agg backend, written atomically as PNG)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from binpose._deps import import_cv2
from binpose.io_utils import atomic_path
from binpose.metrics import accuracy_curve
from synthetic.render import CubeRenderer
from synthetic.report import paper_pairs, seed_range, seeds_label, spearman
from synthetic.training import read_history, read_predictions

if TYPE_CHECKING:
    from synthetic.report import TableRow

__all__ = [
    "contact_sheet",
    "plot_accuracy_curves",
    "plot_distribution",
    "plot_error_vs_distance",
    "plot_training_curves",
    "plot_vs_paper",
]

SPLIT_COLORS = {"train": "tab:blue", "val": "tab:green", "test": "tab:red"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return path


def plot_distribution(
    rotations: Mapping[str, np.ndarray],
    path: str | Path,
    title: str = "",
    centres: np.ndarray | None = None,
    max_points: int = 4000,
) -> Path:
    """The paper's picture of a rotation distribution: R·(1, 0, 0) on the unit sphere.

    The image of (1, 0, 0) is the first column of R. It shows two of the three degrees
    of freedom (rotations about that point are flattened away).

    Args:
        rotations: split -> (N, 3, 3) rotations (object -> world).
        path: PNG to write.
        title: figure title.
        centres: (K, 3, 3) hole centres to mark, or None.
        max_points: at most this many points per split (an even subsample).

    Returns:
        ``path``.
    """
    plt = _pyplot()
    fig = plt.figure(figsize=(4.2 * len(rotations), 4.6))
    u, v = np.mgrid[0 : 2 * np.pi : 25j, 0 : np.pi : 13j]
    for k, (split, R) in enumerate(rotations.items()):
        ax = fig.add_subplot(1, len(rotations), k + 1, projection="3d")
        ax.plot_wireframe(
            np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v), color="0.85", linewidth=0.4
        )
        R = np.asarray(R).reshape(-1, 3, 3)
        step = max(1, int(np.ceil(len(R) / max_points)))
        p = R[::step, :, 0]
        ax.scatter(
            p[:, 0],
            p[:, 1],
            p[:, 2],
            s=1.5,
            alpha=0.7,
            color=SPLIT_COLORS.get(split),
            depthshade=False,
        )
        if centres is not None:
            c = np.asarray(centres)[:, :, 0] * 1.04
            ax.scatter(c[:, 0], c[:, 1], c[:, 2], s=30, marker="x", color="black")
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("z")
        ax.set_box_aspect((1, 1, 1))
        ax.set_title(f"{split} ({len(R)})", color=SPLIT_COLORS.get(split))
    marks = "; x = hole centres" if centres is not None else ""
    fig.suptitle((title or "R · (1, 0, 0)") + marks)
    return _save(fig, path)


def contact_sheet(
    rotations: np.ndarray,
    textures: Sequence[str] = ("voronoi", "strong", "monochrome"),
    size: int = 256,
    antialias: int = 1,
    palette: str = "reference",
) -> np.ndarray:
    """A grid of renders: one row per texture style, one column per rotation.

    Args:
        rotations: (C, 3, 3) object -> world rotations (the columns).
        textures: texture styles (the rows).
        size: side of each image in pixels.
        antialias: k×k rays per pixel.
        palette: the textures' colours (:data:`synthetic.textures.TEXTURE_PALETTES`).

    Returns:
        (rows·(size+4)+4, C·(size+4)+4, 3) uint8 RGB image, each tile labelled with its
        texture and Euler-free index.
    """

    cv2 = import_cv2()
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    gap = 4
    rows, cols = len(textures), len(rotations)
    sheet = np.full((rows * (size + gap) + gap, cols * (size + gap) + gap, 3), 255, np.uint8)
    for r, texture in enumerate(textures):
        renderer = CubeRenderer(texture, size, antialias=antialias, palette=palette)
        for c, R in enumerate(rotations):
            tile = np.ascontiguousarray(renderer.render(R))
            cv2.putText(
                tile,
                f"{texture} #{c}",
                (6, 18),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
            )
            y, x = gap + r * (size + gap), gap + c * (size + gap)
            sheet[y : y + size, x : x + size] = tile
    return sheet


def _config_label(row: TableRow) -> str:
    return f"{row.id} {row.representation} {row.loss}"


def _colors(n: int) -> list:
    plt = _pyplot()
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cmap(i % cmap.N) for i in range(n)]


def plot_accuracy_curves(rows: Sequence[TableRow], path: str | Path, title: str = "") -> Path:
    """Accuracy curves: share of test errors below each threshold, log x-axis.

    Args:
        rows: ``synthetic.report.TableRow`` items (their seeds' test errors are pooled).
        path: PNG to write.
        title: figure title.

    Returns:
        ``path``.
    """

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 5.5))
    thresholds = np.logspace(-1, np.log10(180.0), 300)
    # One colour per representation, one line style per loss within it.
    reps = list(dict.fromkeys(r.representation for r in rows))
    colors = dict(zip(reps, _colors(max(len(reps), 10)), strict=False))
    styles = ["-", "--", ":", "-."]
    seen: dict[str, int] = {}
    for row in rows:
        k = seen[row.representation] = seen.get(row.representation, -1) + 1
        errors = np.concatenate([read_predictions(d)[0] for d in row.run_dirs])
        ax.plot(
            thresholds,
            accuracy_curve(errors, thresholds),
            styles[k % len(styles)],
            color=colors[row.representation],
            label=_config_label(row),
            linewidth=1.4,
        )
    ax.set_xscale("log")
    ax.set_xlim(thresholds[0], thresholds[-1])
    ax.set_ylim(0, 1)
    ax.set_xlabel("rotation error threshold e_RE (degrees, log scale)")
    ax.set_ylabel("share of test images below the threshold")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.set_title(title or "accuracy curves")
    return _save(fig, path)


def plot_training_curves(rows: Sequence[TableRow], path: str | Path, title: str = "") -> Path:
    """Mean training (dashed) and validation (solid) e_RE per epoch, one panel per
    representation, first seed.

    Args:
        rows: ``synthetic.report.TableRow`` items.
        path: PNG to write.
        title: figure title.

    Returns:
        ``path``.
    """

    plt = _pyplot()
    reps: dict[str, list[TableRow]] = {}
    for row in rows:
        reps.setdefault(row.representation, []).append(row)
    n = len(reps)
    cols = min(4, n)
    nrows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(4.0 * cols, 3.0 * nrows), squeeze=False)
    for ax, (rep, members) in zip(axes.flat, reps.items(), strict=False):
        for row, color in zip(members, _colors(len(members)), strict=True):
            h = read_history(row.run_dirs[0])
            epochs = [x["epoch"] for x in h]
            ax.plot(epochs, [x["train_mean_deg"] for x in h], "--", color=color, linewidth=1)
            ax.plot(
                epochs,
                [x["val_mean_deg"] for x in h],
                "-",
                color=color,
                linewidth=1.4,
                label=f"{row.id} {row.loss}",
            )
        ax.set_yscale("log")
        ax.set_title(rep, fontsize=10)
        ax.set_xlabel("epoch")
        ax.set_ylabel("mean e_RE (°)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle((title or "training curves") + " (dashed: training, solid: validation)")
    fig.tight_layout()
    return _save(fig, path)


def plot_error_vs_distance(
    rows: Sequence[TableRow], path: str | Path, top: int = 6, title: str = ""
) -> Path:
    """Test error against distance to the training set, with a least-squares line per
    method, for the ``top`` configurations with the lowest mean error (first seed).

    Args:
        rows: ``synthetic.report.TableRow`` items.
        path: PNG to write.
        top: how many configurations (the paper shows the 6 best).
        title: figure title.

    Returns:
        ``path``.
    """

    plt = _pyplot()
    best = sorted(rows, key=lambda r: r.mean["mean"])[:top]
    fig, ax = plt.subplots(figsize=(8.5, 5.5))
    for row, color in zip(best, _colors(len(best)), strict=True):
        err, dist = read_predictions(row.run_dirs[0])
        ax.scatter(dist, err, s=4, alpha=0.35, color=color)
        if len(dist) > 1 and np.ptp(dist) > 0:
            slope, icpt = np.polyfit(dist, err, 1)
            xs = np.array([dist.min(), dist.max()])
            ax.plot(
                xs,
                slope * xs + icpt,
                color=color,
                linewidth=2,
                label=f"{_config_label(row)}: {slope:.2f}°/° + {icpt:.1f}°",
            )
    ax.set_xlabel("distance of the test rotation to the nearest training rotation (°)")
    ax.set_ylabel("test error e_RE (°)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, title="least-squares line")
    ax.set_title(title or f"test error against distance to the training set ({top} best)")
    return _save(fig, path)


def plot_vs_paper(rows: Sequence[TableRow], dataset: str, path: str | Path) -> Path | None:
    """Our mean test error per configuration against the paper's, log-log.

    Each configuration the paper reports is a numbered point at (paper's mean, our mean
    over the seeds); with several seeds a vertical bar spans our seeds' lowest to highest
    mean and small dots mark each seed. A ranking that agreed with the paper's would rise
    monotonically from left to right; the dotted line is the paper's error times the
    median ratio of ours to the paper's (a constant factor, as a smaller protocol gives).

    Args:
        rows: ``synthetic.report.TableRow`` items (``mean``, ``by_seed`` in degrees).
        dataset: dataset name (a key of ``synthetic.paper_results.PAPER_RESULTS``).
        path: PNG to write.

    Returns:
        ``path``, or None (nothing written) when the paper has none of these rows.
    """
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    common, ys, xs = paper_pairs(list(rows), dataset)
    if not common:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 6.0))
    reps = list(dict.fromkeys(r.representation for r in common))
    colors = dict(zip(reps, _colors(max(len(reps), 10)), strict=False))
    for row, x, y in zip(common, xs, ys, strict=True):
        color = colors[row.representation]
        seeds = [m["mean"] for m in row.by_seed.values()]
        if len(seeds) > 1:
            ax.plot([x, x], [min(seeds), max(seeds)], color=color, linewidth=1.2, alpha=0.7)
            ax.scatter([x] * len(seeds), seeds, s=8, color=color, alpha=0.7)
        ax.scatter([x], [y], s=40, color=color, edgecolor="black", linewidth=0.5, zorder=3)
        ax.annotate(str(row.id), (x, y), xytext=(4, 3), textcoords="offset points", fontsize=8)
    for rep in reps:  # one legend entry per representation
        ax.scatter([], [], s=40, color=colors[rep], edgecolor="black", linewidth=0.5, label=rep)
    ratio = float(np.median(ys / xs))
    line = np.array([xs.min() * 0.8, xs.max() * 1.25])
    ax.plot(line, ratio * line, ":", color="grey", label=f"paper × {ratio:.1f} (median ratio)")
    ticks = FixedLocator([1, 2, 3, 5, 10, 20, 30, 50, 100, 180])
    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(ticks)
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("paper: mean test e_RE (°, log scale)")
    ax.set_ylabel("ours: mean test e_RE (°, log scale)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    lo, hi = seed_range(common)
    over = f", bars: our {seeds_label(lo, hi)} seeds' range" if hi > 1 else ""
    ax.set_title(
        f"{dataset}: ours against the paper, Spearman {spearman(ys, xs):.2f} "
        f"over {len(common)}{over}",
        fontsize=10,
    )
    return _save(fig, path)
