"""The paper's results table from a benchmark folder: Markdown and CSV, best values marked.

Columns as in the paper: Id, Representation, Loss function, Mean, Median (e_RE in
degrees), mAA(5°), mAA(10°), mAA(20°) (threshold-mean mAA, ``binpose.metrics.maa``). With
several seeds each cell is mean ± standard deviation over the seeds, and the best value
(lowest error, highest mAA, compared on the seed means) of each column is bold.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from binpose.io_utils import atomic_write, atomic_write_text
from synthetic.paper_results import PAPER_COLUMNS, PAPER_RESULTS
from synthetic.training import read_history

__all__ = [
    "METRICS",
    "TableRow",
    "aggregate",
    "collect_runs",
    "late_epoch_markdown",
    "markdown_table",
    "paper_comparison_markdown",
    "paper_pairs",
    "seed_range",
    "seeds_label",
    "spearman",
    "write_tables",
]

METRICS = ("mean", "median", "maa5", "maa10", "maa20")
HEADERS = ("Mean", "Median", "mAA(5°)", "mAA(10°)", "mAA(20°)")
LOWER_IS_BETTER = {"mean": True, "median": True, "maa5": False, "maa10": False, "maa20": False}


@dataclass
class TableRow:
    """One configuration's results over its seeds.

    Attributes:
        id: configuration id.
        name: configuration name.
        representation: the paper's representation label.
        loss: the paper's loss label.
        mean: metric -> mean over seeds.
        std: metric -> standard deviation over seeds (0 for one seed).
        seeds: number of seeds.
        train_seconds: mean training time per seed.
        run_dirs: the seed folders.
        by_seed: seed -> metric -> value, the runs the means average.
    """

    id: int
    name: str
    representation: str
    loss: str
    mean: dict[str, float]
    std: dict[str, float]
    seeds: int
    train_seconds: float
    run_dirs: list[Path]
    by_seed: dict[int, dict[str, float]] = field(default_factory=dict)


def collect_runs(results_dir: str | Path) -> dict[int, list[dict[str, Any]]]:
    """Completed runs under ``results_dir/runs``: config id -> results (one per seed).

    Each result is the run's ``result.json`` with ``"run_dir"`` added.
    """
    runs: dict[int, list[dict[str, Any]]] = {}
    for path in sorted(Path(results_dir).glob("runs/*/seed*/result.json")):
        result = json.loads(path.read_text(encoding="utf-8"))
        if result.get("complete"):
            result["run_dir"] = path.parent
            runs.setdefault(int(result["config"]["id"]), []).append(result)
    return dict(sorted(runs.items()))


def aggregate(runs: dict[int, list[dict[str, Any]]]) -> list[TableRow]:
    """One :class:`TableRow` per configuration, ordered by id."""
    rows = []
    for cid, results in sorted(runs.items()):
        values = {m: np.array([r["metrics"][m] for r in results]) for m in METRICS}
        c = results[0]["config"]
        rows.append(
            TableRow(
                id=cid,
                name=c["name"],
                representation=c["representation_label"],
                loss=c["loss"],
                mean={m: float(v.mean()) for m, v in values.items()},
                std={m: float(v.std(ddof=1)) if len(v) > 1 else 0.0 for m, v in values.items()},
                seeds=len(results),
                train_seconds=float(np.mean([r["train_seconds"] for r in results])),
                run_dirs=[Path(r["run_dir"]) for r in results],
                by_seed={
                    int(r["seed"]): {m: float(r["metrics"][m]) for m in METRICS} for r in results
                },
            )
        )
    return rows


def _best(rows: list[TableRow], metric: str) -> float:
    vals = [r.mean[metric] for r in rows]
    return min(vals) if LOWER_IS_BETTER[metric] else max(vals)


def _cell(row: TableRow, metric: str, best: float | None) -> str:
    """``mean ± std`` for a row of several seeds, the bare value for one (no spread to say)."""
    text = f"{row.mean[metric]:.2f}"
    if row.seeds > 1:
        text += f" ± {row.std[metric]:.2f}"
    return f"**{text}**" if best is not None and round(row.mean[metric], 6) == best else text


def paper_pairs(
    rows: list[TableRow], dataset: str
) -> tuple[list[TableRow], np.ndarray, np.ndarray]:
    """The rows the paper also reports for ``dataset``, with both mean errors.

    Returns:
        (rows, ours, theirs): the rows whose id the paper has, in order, and (N,) arrays
        of our seed-averaged mean e_RE and the paper's, in degrees; empty when the paper
        has no such rows or no such dataset.
    """
    paper = PAPER_RESULTS.get(dataset, {})
    common = [r for r in rows if r.id in paper]
    ours = np.array([r.mean["mean"] for r in common])
    theirs = np.array([paper[r.id][0] for r in common])
    return common, ours, theirs


def seed_range(rows: list[TableRow]) -> tuple[int, int]:
    """The fewest and most finished seeds of the (non-empty) rows: unequal while a run is
    in progress."""
    return min(r.seeds for r in rows), max(r.seeds for r in rows)


def seeds_label(lo: int, hi: int) -> str:
    """``"3"``, or ``"1–2"`` for rows of unequal seed counts."""
    return str(lo) if lo == hi else f"{lo}–{hi}"


def markdown_table(rows: list[TableRow]) -> str:
    """The paper's table in Markdown; best value of each column in bold.

    A row of several seeds shows mean ± std; while the rows hold different numbers of
    seeds (a run in progress) a Seeds column says how many each averages.
    """
    if not rows:
        return "(no completed configurations yet)\n"
    lo, hi = seed_range(rows)
    mixed = lo != hi
    best: dict[str, float | None] = {}
    for m in METRICS:  # no mark where every row ties (e.g. all mAA 0.00)
        vals = {round(r.mean[m], 6) for r in rows}
        best[m] = round(_best(rows, m), 6) if len(vals) > 1 else None
    seeds_head, seeds_rule = (" Seeds |", "---:|") if mixed else ("", "")
    lines = [
        f"| Id | Representation | Loss function |{seeds_head} " + " | ".join(HEADERS) + " |",
        f"|---:|---|---|{seeds_rule}" + "---:|" * len(HEADERS),
    ]
    for r in rows:
        cells = [_cell(r, m, best[m]) for m in METRICS]
        seeds = f" {r.seeds} |" if mixed else ""
        lines.append(
            f"| {r.id} | {r.representation} | {r.loss} |{seeds} " + " | ".join(cells) + " |"
        )
    return "\n".join(lines) + "\n"


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation of two equally long sequences (average ranks for ties)."""

    def ranks(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        order = np.argsort(x, kind="stable")
        r = np.empty(len(x))
        r[order] = np.arange(len(x))
        for v in np.unique(x):  # average the ranks of ties
            r[x == v] = r[x == v].mean()
        return r

    ra, rb = ranks(a), ranks(b)
    if len(ra) < 2 or ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def _seed_correlations(common: list[TableRow], theirs: np.ndarray) -> list[str]:
    """Lines on how much of the correlation with the paper is seed noise.

    For the seeds every row of ``common`` has (two or more), the Spearman correlation of
    each seed's mean errors alone with the paper's (``theirs``, aligned with ``common``),
    and of each pair of our seeds with each other: the agreement two runs of the same
    protocol reach, roughly the most to expect of the agreement with another lab's single
    run. Nothing while fewer than two seeds are shared.
    """
    shared = sorted(set.intersection(*(set(r.by_seed) for r in common)))
    if len(shared) < 2 or len(common) < 2:
        return []
    per_seed = {s: np.array([r.by_seed[s]["mean"] for r in common]) for s in shared}
    alone = ", ".join(f"{spearman(per_seed[s], theirs):.2f} (seed {s})" for s in shared)
    pairs = [
        f"{spearman(per_seed[a], per_seed[b]):.2f} (seeds {a} and {b})"
        for i, a in enumerate(shared)
        for b in shared[i + 1 :]
    ]
    return [
        "",
        f"Each seed alone against the paper: {alone}. Our seeds against each other: "
        f"{', '.join(pairs)}: the agreement two runs of this same protocol reach, so a "
        "correlation with the paper's single run near these is as close as seed noise lets "
        "the two tables come.",
    ]


def paper_comparison_markdown(rows: list[TableRow], dataset: str) -> str:
    """Our numbers beside the paper's for the same dataset, with ranks by mean error.

    Args:
        rows: our aggregated results.
        dataset: the dataset name (a key of :data:`synthetic.paper_results.PAPER_RESULTS`).

    Returns:
        Markdown: one table with every metric as "ours | paper" for the configurations the
        paper has (ids 1..20), the ranks by mean error, the Spearman rank correlation of
        the mean errors (and, with two or more seeds, of each seed alone and of our seeds
        with each other), and our rows for configurations the paper lacks (21..23); an
        explanatory line when there is nothing to compare.
    """
    common, ours, theirs = paper_pairs(rows, dataset)
    if not common:
        return f"(no paper results to compare for dataset {dataset!r})\n"
    paper = PAPER_RESULTS[dataset]
    rank_ours = np.argsort(np.argsort(ours, kind="stable"), kind="stable") + 1
    rank_theirs = np.argsort(np.argsort(theirs, kind="stable"), kind="stable") + 1
    head = " | ".join(f"{h} | {h} (paper)" for h in HEADERS)
    lo, hi = seed_range(rows)
    seeds = seeds_label(lo, hi)
    of_seeds = f" (ours: the mean over {seeds} seeds)" if hi > 1 else ""
    lines = [f"Dataset `{dataset}`: ours beside the paper's{of_seeds}; e_RE in degrees.", ""]
    if lo != hi:
        lines += [
            f"Not every row has all its seeds yet ({seeds}, see `table.md`): the ranks and "
            "the correlation move as the rest land.",
            "",
        ]
    lines += [
        f"| Id | Representation | Loss | {head} | Rank | Rank (paper) |",
        "|---:|---|---|" + "---:|" * (2 * len(HEADERS) + 2),
    ]
    for k, r in enumerate(common):
        p = dict(zip(PAPER_COLUMNS, paper[r.id], strict=True))
        cells = " | ".join(f"{r.mean[m]:.2f} | {p[m]:.2f}" for m in METRICS)
        lines.append(
            f"| {r.id} | {r.representation} | {r.loss} | {cells} "
            f"| {rank_ours[k]} | {rank_theirs[k]} |"
        )
    rho = spearman(ours, theirs)
    lines += [
        "",
        f"Spearman rank correlation of the mean errors over {len(common)} "
        f"configurations: {rho:.2f}",
    ]
    lines += _seed_correlations(common, theirs)
    extra = [r for r in rows if r.id not in paper]
    if extra:
        lines += [
            "",
            "Configurations beyond the paper (ours only):",
            "",
            "| Id | Representation | Loss | " + " | ".join(HEADERS) + " |",
            "|---:|---|---|" + "---:|" * len(HEADERS),
        ]
        for r in extra:
            cells = " | ".join(f"{r.mean[m]:.2f}" for m in METRICS)
            lines.append(f"| {r.id} | {r.representation} | {r.loss} | {cells} |")
    return "\n".join(lines) + "\n"


def late_epoch_markdown(rows: list[TableRow], window: int = 4) -> str:
    """How much the reported (last-epoch) model's validation error moves near the end.

    The paper reports the model after the last epoch. On a short protocol the validation
    error can still swing from one epoch to the next (Adam at a constant rate, batch-norm
    statistics that lag the weights), and this table says how far, per configuration:
    the last epoch's validation mean e_RE and the lowest and highest of the last
    ``window`` epochs (over seeds: their means).

    Args:
        rows: aggregated rows (their ``run_dirs`` hold ``history.csv``).
        window: how many final epochs to look at.

    Returns:
        Markdown (a line saying so when no run has a history).
    """
    lines = [
        f"| Id | Representation | Loss | Val mean, last epoch | Val mean, min of last {window} "
        f"| Val mean, max of last {window} | Test mean |",
        "|---:|---|---|---:|---:|---:|---:|",
    ]

    n = 0
    for r in rows:
        last, lo, hi = [], [], []
        for d in r.run_dirs:
            if not (Path(d) / "history.csv").is_file():
                continue
            val = [h["val_mean_deg"] for h in read_history(d)]
            if val:
                last.append(val[-1])
                lo.append(min(val[-window:]))
                hi.append(max(val[-window:]))
        if last:
            n += 1
            lines.append(
                f"| {r.id} | {r.representation} | {r.loss} | {np.mean(last):.2f} "
                f"| {np.mean(lo):.2f} | {np.mean(hi):.2f} | {r.mean['mean']:.2f} |"
            )
    return "\n".join(lines) + "\n" if n else "(no training histories)\n"


def write_tables(results_dir: str | Path, dataset: str | None = None) -> list[TableRow]:
    """Write ``table.md``, ``table.csv`` (and ``table_vs_paper.md``) into ``results_dir``.

    Args:
        results_dir: the benchmark folder.
        dataset: dataset name for the paper comparison (None: skip it).

    Returns:
        The aggregated rows.
    """
    results_dir = Path(results_dir)
    rows = aggregate(collect_runs(results_dir))
    title = f"Test-set results{f' on dataset `{dataset}`' if dataset else ''}"
    lo, hi = seed_range(rows) if rows else (1, 1)
    note = ""
    if lo != hi:  # a run in progress
        note = (
            f" (mean ± std over the seeds finished so far, {seeds_label(lo, hi)} per row: "
            "its Seeds)"
        )
    elif hi > 1:
        note = f" (mean ± std over {hi} seeds)"
    atomic_write_text(
        results_dir / "table.md",
        f"{title}{note}; e_RE in degrees, best of each column in bold.\n\n{markdown_table(rows)}"
        "\nValidation mean e_RE (degrees) near the end of training: the reported model is "
        "the last epoch's, so this is how much that choice can move the figures.\n\n"
        f"{late_epoch_markdown(rows)}",
    )
    cols = ["id", "name", "representation", "loss", "seeds"]
    cols += [x for m in METRICS for x in (m, f"{m}_std")] + ["train_seconds"]
    with atomic_write(results_dir / "table.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow(
                [r.id, r.name, r.representation, r.loss, r.seeds]
                + [f"{x:.6f}" for m in METRICS for x in (r.mean[m], r.std[m])]
                + [f"{r.train_seconds:.1f}"]
            )
    if dataset is not None:
        atomic_write_text(
            results_dir / "table_vs_paper.md", paper_comparison_markdown(rows, dataset)
        )
    return rows
