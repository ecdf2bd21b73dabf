"""Evaluation: run checkpoints over a split, the paper's table, accuracy curves, CSVs.

Importing this package is cheap (torch, open3d and matplotlib load when used).
"""

from __future__ import annotations

from binpose.evaluation.evaluate import (
    SPLIT_CHOICES,
    CheckpointEvaluation,
    ScanResult,
    evaluate_checkpoints,
    evaluate_predictors,
    select_entries,
)
from binpose.evaluation.plots import Curve, plot_accuracy_curves
from binpose.evaluation.report import markdown_report, per_scan_csv, results_json, write_reports
from binpose.evaluation.tables import (
    PAPER_COLUMNS,
    Column,
    best_flags,
    format_csv_table,
    format_markdown_table,
    summarize_errors,
)

__all__ = [
    "PAPER_COLUMNS",
    "SPLIT_CHOICES",
    "CheckpointEvaluation",
    "Column",
    "Curve",
    "ScanResult",
    "best_flags",
    "evaluate_checkpoints",
    "evaluate_predictors",
    "format_csv_table",
    "format_markdown_table",
    "markdown_report",
    "per_scan_csv",
    "plot_accuracy_curves",
    "results_json",
    "select_entries",
    "summarize_errors",
    "write_reports",
]
