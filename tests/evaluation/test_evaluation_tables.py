"""The paper's table: formatting, best-value marking, CSV round trip."""

from __future__ import annotations

import csv
import io
import math

from binpose.evaluation.tables import (
    PAPER_COLUMNS,
    Column,
    best_flags,
    format_csv_table,
    format_markdown_table,
)

ROWS = [
    {
        "id": 11,
        "representation": "A-A 4D",
        "loss": "L2",
        "mean": 57.94,
        "median": 42.68,
        "maa5": 0.01,
        "maa10": 0.02,
        "maa20": 0.08,
        "t_mean_mm": 40.0,
        "t_median_mm": 30.0,
    },
    {
        "id": 15,
        "representation": "Stereo 5D",
        "loss": "e_RE",
        "mean": 23.35,
        "median": 15.22,
        "maa5": 0.08,
        "maa10": 0.16,
        "maa20": 0.34,
        "t_mean_mm": 20.04,
        "t_median_mm": 10.0,
    },
    {
        "id": 18,
        "representation": "GS 6D",
        "loss": "e_RE",
        "mean": 23.16,
        "median": 13.93,
        "maa5": 0.05,
        "maa10": 0.17,
        "maa20": 0.38,
        "t_mean_mm": 20.01,  # ties 20.04 at one decimal: both best
        "t_median_mm": float("nan"),
    },
]


def _cells(md: str) -> list[list[str]]:
    lines = md.strip().splitlines()
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]


def test_markdown_marks_the_paper_best_values_bold():
    md = format_markdown_table(ROWS)
    header = md.splitlines()[0]
    assert [h.strip() for h in header.strip("|").split("|")] == [c.header for c in PAPER_COLUMNS]
    cells = _cells(md)
    col = {c.key: i for i, c in enumerate(PAPER_COLUMNS)}
    # lowest mean / median: row 18; highest mAA(5): 15; mAA(10), mAA(20): 18
    assert cells[2][col["mean"]] == "**23.16**"
    assert cells[1][col["mean"]] == "23.35"
    assert cells[2][col["median"]] == "**13.93**"
    assert cells[1][col["maa5"]] == "**0.08**"
    assert cells[2][col["maa5"]] == "0.05"
    assert cells[2][col["maa10"]] == "**0.17**"
    assert cells[2][col["maa20"]] == "**0.38**"
    # text columns are never marked
    assert cells[0][col["representation"]] == "A-A 4D"
    assert all("**" not in c for c in cells[0])  # the worst row has no best value


def test_ties_at_displayed_precision_are_all_marked_and_nan_never():
    flags = best_flags(ROWS, PAPER_COLUMNS)
    assert "t_mean_mm" in flags[1] and "t_mean_mm" in flags[2]
    assert "t_median_mm" in flags[1] and "t_median_mm" not in flags[2]
    md = format_markdown_table(ROWS)
    assert "| nan |" in md


def test_single_row_and_unmarked_tables():
    assert best_flags(ROWS[:1], PAPER_COLUMNS) == [set()]
    assert "**" not in format_markdown_table(ROWS, mark_best=False)


def test_csv_holds_full_precision_and_parses_back():
    rows = [dict(r, mean=r["mean"] + 1e-7) for r in ROWS]
    text = format_csv_table(rows)
    parsed = list(csv.DictReader(io.StringIO(text)))
    assert [p["id"] for p in parsed] == ["11", "15", "18"]
    for p, r in zip(parsed, rows, strict=True):
        assert float(p["mean"]) == r["mean"]
        assert p["representation"] == r["representation"]
    assert math.isnan(float(parsed[2]["t_median_mm"]))


def test_custom_column_formats():
    cols = (Column("name", "Name"), Column("x", "X", ".3f", "max"))
    md = format_markdown_table([{"name": "a", "x": 0.12345}, {"name": "b", "x": 0.5}], cols)
    assert "| b | **0.500** |" in md
    assert "| a | 0.123 |" in md


def test_a_column_where_every_row_ties_marks_nothing():
    rows = [dict(r, maa5=0.0) for r in ROWS]
    flags = best_flags(rows, PAPER_COLUMNS)
    assert all("maa5" not in f for f in flags)
    assert "mean" in flags[2]
