"""The paper's results table as Markdown, CSV and JSON, with the best values marked.

A table is a list of rows (plain dicts) and a list of :class:`Column` s. Each column says
how to format its value and whether lower or higher is better, so that the best value of
every column is found by one rule: the best *displayed* value (numbers equal at the shown
precision tie and are all marked). Markdown marks the best in bold, as the paper does.

The standard columns (:data:`PAPER_COLUMNS`) are the paper's: Id, Representation, Loss,
Mean, Median, mAA(5°), mAA(10°), mAA(20°) (rotation errors in degrees, symmetry-aware), and
binpose adds the translation error (mean and median, mm).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal, TypeAlias

import numpy as np

Cell: TypeAlias = "str | float | None"
"""The value of one table cell: text, a number (int or float), or None (an empty cell)."""

Row: TypeAlias = "Mapping[str, Cell]"
"""One table row: column key -> cell value."""

__all__ = [
    "PAPER_COLUMNS",
    "Column",
    "best_flags",
    "format_csv_table",
    "format_markdown_table",
    "summarize_errors",
]


@dataclass(frozen=True)
class Column:
    """One table column.

    Attributes:
        key: the row dict's key.
        header: the column title.
        fmt: a format spec for numbers (e.g. ``".2f"``); strings are shown as they are.
        better: ``"min"`` or ``"max"`` when the column's best value is marked, else None.
    """

    key: str
    header: str
    fmt: str = ""
    better: Literal["min", "max"] | None = None

    def show(self, value: Cell) -> str:
        """The cell text for ``value`` (empty for None, ``nan`` for NaN)."""
        if value is None:
            return ""
        if isinstance(value, (float, np.floating)):
            return "nan" if math.isnan(float(value)) else format(float(value), self.fmt)
        if isinstance(value, (int, np.integer)) and self.fmt:
            return format(int(value), "d")
        return str(value)


PAPER_COLUMNS: tuple[Column, ...] = (
    Column("id", "Id"),
    Column("representation", "Representation"),
    Column("loss", "Loss"),
    Column("mean", "Mean", ".2f", "min"),
    Column("median", "Median", ".2f", "min"),
    Column("maa5", "mAA(5°)", ".2f", "max"),
    Column("maa10", "mAA(10°)", ".2f", "max"),
    Column("maa20", "mAA(20°)", ".2f", "max"),
    Column("t_mean_mm", "t mean (mm)", ".1f", "min"),
    Column("t_median_mm", "t median (mm)", ".1f", "min"),
)
"""The paper's columns plus the translation error."""


def summarize_errors(rot_err_deg: np.ndarray, t_err_mm: np.ndarray | None) -> dict[str, float]:
    """The table's numbers from per-scan errors.

    Args:
        rot_err_deg: (N,) symmetry-aware rotation errors, degrees.
        t_err_mm: (N,) translation errors, mm, or None (then the t keys are NaN).

    Returns:
        ``{"mean", "median", "maa5", "maa10", "maa20"}`` from
        :func:`binpose.metrics.summarize_rotation_errors` (degrees / fractions), plus
        ``"t_mean_mm"``, ``"t_median_mm"`` and ``"n"``.
    """
    from binpose.metrics import summarize_rotation_errors

    rot = np.asarray(rot_err_deg, dtype=np.float64).reshape(-1)
    if rot.size == 0:
        raise ValueError("summarize_errors needs at least one error, got none")
    out = {k: float(v) for k, v in summarize_rotation_errors(rot).items()}
    if t_err_mm is None:
        out["t_mean_mm"] = out["t_median_mm"] = float("nan")
    else:
        t = np.asarray(t_err_mm, dtype=np.float64).reshape(-1)
        if t.shape != rot.shape:
            raise ValueError(f"t_err_mm has {t.shape} errors, rot_err_deg {rot.shape}")
        out["t_mean_mm"] = float(np.mean(t))
        out["t_median_mm"] = float(np.median(t))
    out["n"] = int(rot.size)
    return out


def best_flags(rows: Sequence[Row], columns: Sequence[Column]) -> list[set[str]]:
    """For each row, the keys of the columns in which it holds the best displayed value.

    Values are compared as displayed (rounded by the column's format), so ties at the shown
    precision are all best. NaN and missing values are never best. A column with fewer than
    two values, or in which every row shows the same value, marks nothing.
    """
    flags: list[set[str]] = [set() for _ in rows]
    for col in columns:
        if col.better is None:
            continue
        shown: list[float | None] = []
        for row in rows:
            v = row.get(col.key)
            try:
                num = float(col.show(v)) if v is not None else math.nan
            except ValueError:
                num = math.nan
            shown.append(None if math.isnan(num) else num)
        vals = [x for x in shown if x is not None]
        if len(vals) < 2 or min(vals) == max(vals):
            continue  # nothing to compare, or every row ties: marking all says nothing
        best = min(vals) if col.better == "min" else max(vals)
        for i, x in enumerate(shown):
            if x is not None and x == best:
                flags[i].add(col.key)
    return flags


def format_markdown_table(
    rows: Sequence[Row],
    columns: Sequence[Column] = PAPER_COLUMNS,
    mark_best: bool = True,
    emphasis: Callable[[str], str] = lambda s: f"**{s}**",
) -> str:
    """A GitHub-flavoured Markdown table; the best value of each ranked column in bold.

    Args:
        rows: one dict per table row, keyed by the columns' ``key``.
        columns: the columns to show (default: the paper's plus translation).
        mark_best: mark the best values (see :func:`best_flags`).
        emphasis: how a best cell is written (default bold).

    Returns:
        The table, one line per row, ending with a newline.
    """
    flags = best_flags(rows, columns) if mark_best else [set() for _ in rows]
    header = "| " + " | ".join(c.header for c in columns) + " |"
    align = "|" + "|".join("---:" if c.fmt else "---" for c in columns) + "|"
    lines = [header, align]
    for row, best in zip(rows, flags, strict=True):
        cells = []
        for c in columns:
            text = c.show(row.get(c.key))
            cells.append(emphasis(text) if c.key in best and text else text)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def format_csv_table(rows: Sequence[Row], columns: Sequence[Column] = PAPER_COLUMNS) -> str:
    """The table as CSV (full precision, no marking); the header holds the column keys."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([c.key for c in columns])
    for row in rows:
        out = []
        for c in columns:
            v = row.get(c.key)
            out.append("" if v is None else (repr(float(v)) if isinstance(v, float) else v))
        writer.writerow(out)
    return buf.getvalue()
