"""The reports of an evaluation: the paper's table (Markdown, CSV), the verification and
BOP tables, per-scan CSV, results JSON and the accuracy and risk-coverage plots.

:mod:`binpose.evaluation.evaluate` scores the scans; this module only writes what it
scored (:class:`~binpose.evaluation.evaluate.CheckpointEvaluation`).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from binpose._deps import optional
from binpose.evaluation.evaluate import CheckpointEvaluation
from binpose.evaluation.plots import Curve, RiskCurve, plot_accuracy_curves, plot_risk_coverage
from binpose.evaluation.tables import PAPER_COLUMNS, Column, format_csv_table, format_markdown_table
from binpose.io_utils import atomic_write_text

__all__ = [
    "PER_SCAN_FIELDS",
    "bop_table",
    "markdown_report",
    "per_scan_csv",
    "results_json",
    "verification_table",
    "write_reports",
]

MAX_LISTED_SKIPS = 20  # skipped scans listed in table.md (all of them are in results.json)


def markdown_report(evals: Sequence[CheckpointEvaluation], title: str = "") -> str:
    """The paper's table (best values bold), plus the after-ICP table when ICP ran."""
    parts = []
    if title:
        parts.append(f"# {title}\n")
    n = len(evals[0].results) if evals else 0
    skipped = evals[0].skipped if evals else []
    note = f" ({len(skipped)} skipped, listed below)" if skipped else ""
    parts.append(
        f"Rotation errors in degrees (symmetry-aware), mAA as fractions, translation in mm; "
        f"{n} scans{note}.\n"
    )
    with_icp = any(e.has_icp for e in evals)
    if with_icp:
        parts.append("## Network\n")
    parts.append(format_markdown_table([e.table_row() for e in evals]))
    if with_icp:
        parts.append("\n## After ICP\n")
        parts.append(format_markdown_table([e.table_row(icp=True) for e in evals if e.has_icp]))
        rates = ", ".join(
            f"{e.config_id}: {e.to_dict()['icp']['accepted_rate']:.0%}" for e in evals if e.has_icp
        )
        parts.append(f"\nICP accepted (per Id): {rates}\n")
    parts.append(verification_table(evals))
    parts.append(bop_table(evals))
    if skipped:
        parts.append("\n## Skipped scans\n")
        parts.extend(f"- `{k.path}`: {k.reason}" for k in skipped[:MAX_LISTED_SKIPS])
        if len(skipped) > MAX_LISTED_SKIPS:
            parts.append(f"- ... and {len(skipped) - MAX_LISTED_SKIPS} more (results.json)")
    return "\n".join(parts)


def verification_table(evals: Sequence[CheckpointEvaluation]) -> str:
    """Markdown: per checkpoint, the share of final poses verified and their accuracy."""
    lines = [
        "\n## Verification of the final poses\n",
        "Final pose: after ICP when it ran, else the network's. Verified: calibrated "
        "confidence at or above the calibration's threshold (risk_coverage.png shows "
        "the whole trade-off).\n",
        "| Id | verified | verified < 2° | verified < 5° | unverified < 5° | all < 2° | all < 5° |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]

    def pct(x: float) -> str:
        return "–" if math.isnan(x) else f"{100 * x:.1f} %"

    for e in evals:
        if not e.results:
            continue
        v = e.verification_summary()
        lines.append(
            f"| {e.config_id} | {pct(v['verified_share'])} ({v['n_verified']}) | "
            f"{pct(v['verified_lt2'])} | {pct(v['verified_lt5'])} | "
            f"{pct(v['unverified_lt5'])} | {pct(v['final_lt2'])} | {pct(v['final_lt5'])} |"
        )
    return "\n".join(lines) + "\n"


def bop_table(evals: Sequence[CheckpointEvaluation]) -> str:
    """Markdown: BOP's ADD-S and MSSD per checkpoint and stage (network, after ICP)."""
    lines = [
        "\n## BOP pose errors\n",
        "ADD-S (mean distance to the closest model point, mm) and MSSD (maximum "
        "symmetry-aware surface distance, mm) as the BOP toolkit defines them; "
        "ADD-S < 0.1 d: share under 10 % of the bin's diameter; AR_MSSD: recall averaged "
        "over 5 %..50 % of the diameter.\n",
        "| Id | stage | ADD-S mean | ADD-S median | ADD-S < 0.1 d | MSSD mean | MSSD median "
        "| AR_MSSD |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for e in evals:
        if not e.results:
            continue
        for stage, icp in (("network", False), ("after ICP", True)):
            if icp and not e.has_icp:
                continue
            b = e.bop_summary(icp)
            lines.append(
                f"| {e.config_id} | {stage} | {b['add_s_mean_mm']:.1f} | "
                f"{b['add_s_median_mm']:.1f} | {b['add_s_lt10pct']:.3f} | "
                f"{b['mssd_mean_mm']:.1f} | {b['mssd_median_mm']:.1f} | {b['ar_mssd']:.3f} |"
            )
    return "\n".join(lines) + "\n"


PER_SCAN_FIELDS = (
    "config",
    "id",
    "path",
    "scene",
    "synthetic",
    "rot_err_deg",
    "t_err_mm",
    "icp_rot_err_deg",
    "icp_t_err_mm",
    "icp_accepted",
    "icp_fitness",
    "icp_rmse_mm",
    "confidence",
    "verified",
    "ambiguous",
    "free_directions",
    "unverified_reason",
    "diameter_mm",
    "add_s_mm",
    "mssd_mm",
    "icp_add_s_mm",
    "icp_mssd_mm",
    "time_total_ms",
    "pose_out",
    "bin",
    "fill_level",
    "fill_empty",
    "fill_overfilled",
)


def per_scan_csv(evals: Sequence[CheckpointEvaluation]) -> str:
    """Per-scan errors of all checkpoints as CSV (one row per checkpoint and scan)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=PER_SCAN_FIELDS, lineterminator="\n")
    w.writeheader()
    for e in evals:
        for r in e.results:
            w.writerow(
                {
                    "config": e.config_name,
                    "id": e.config_id,
                    "path": r.path,
                    "scene": r.scene,
                    "synthetic": int(r.synthetic),
                    "rot_err_deg": repr(r.rot_err_deg),
                    "t_err_mm": repr(r.t_err_mm),
                    "icp_rot_err_deg": "" if r.icp_rot_err_deg is None else repr(r.icp_rot_err_deg),
                    "icp_t_err_mm": "" if r.icp_t_err_mm is None else repr(r.icp_t_err_mm),
                    "icp_accepted": "" if r.icp_accepted is None else int(r.icp_accepted),
                    "icp_fitness": "" if r.icp_fitness is None else repr(r.icp_fitness),
                    "icp_rmse_mm": "" if r.icp_rmse_mm is None else repr(r.icp_rmse_mm),
                    "confidence": repr(float(r.confidence)),
                    "verified": int(bool(r.verified)),
                    "ambiguous": "" if r.ambiguous is None else int(r.ambiguous),
                    "free_directions": " ".join(r.free_directions),
                    "unverified_reason": r.unverified_reason,
                    "diameter_mm": repr(float(r.diameter_mm)),
                    "add_s_mm": repr(float(r.add_s_mm)),
                    "mssd_mm": repr(float(r.mssd_mm)),
                    "icp_add_s_mm": "" if r.icp_add_s_mm is None else repr(r.icp_add_s_mm),
                    "icp_mssd_mm": "" if r.icp_mssd_mm is None else repr(r.icp_mssd_mm),
                    "pose_out": r.pose_out,
                    "time_total_ms": repr(float(r.timing_ms.get("total", math.nan))),
                    "bin": r.bin,
                    "fill_level": "" if r.fill_level is None else repr(float(r.fill_level)),
                    "fill_empty": "" if r.fill_empty is None else int(r.fill_empty),
                    "fill_overfilled": "" if r.fill_overfilled is None else int(r.fill_overfilled),
                }
            )
    return buf.getvalue()


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON-able")


def results_json(evals: Sequence[CheckpointEvaluation]) -> str:
    """The ``--json`` output: a JSON list, one object per checkpoint (NaN as null)."""

    def clean(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x

    return json.dumps([clean(e.to_dict()) for e in evals], indent=2, default=_json_default)


def write_reports(
    evals: Sequence[CheckpointEvaluation], out_dir: str | Path, title: str = ""
) -> dict[str, Path]:
    """Write ``table.md``, ``table.csv``, ``results.json``, ``per_scan.csv``, ``curves.png``
    and ``risk_coverage.png``.

    Every file is written atomically. ``table.csv`` holds the network rows and, with ICP,
    the after-ICP rows (column ``stage``: ``network`` / ``icp``). Without matplotlib (the viz
    extra) the two PNGs are left out, with a note on stderr: the tables are the result.

    Returns:
        ``{"markdown", "csv", "json", "per_scan", "curves", "risk_coverage"}`` -> paths (of
        the files written).
    """

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "markdown": out / "table.md",
        "csv": out / "table.csv",
        "json": out / "results.json",
        "per_scan": out / "per_scan.csv",
        "curves": out / "curves.png",
        "risk_coverage": out / "risk_coverage.png",
    }
    atomic_write_text(paths["markdown"], markdown_report(evals, title))
    rows = [{"stage": "network", "config": e.config_name, **e.table_row()} for e in evals]
    rows += [
        {"stage": "icp", "config": e.config_name, **e.table_row(icp=True)}
        for e in evals
        if e.has_icp
    ]
    cols = (Column("stage", "Stage"), Column("config", "Config"), *PAPER_COLUMNS, Column("n", "N"))
    atomic_write_text(paths["csv"], format_csv_table(rows, cols))
    atomic_write_text(paths["json"], results_json(evals) + "\n")
    atomic_write_text(paths["per_scan"], per_scan_csv(evals))
    pngs = f"{paths['curves'].name} and {paths['risk_coverage'].name}"
    if optional("matplotlib", "plotting", note=f"not drawing {pngs}") is None:
        del paths["curves"], paths["risk_coverage"]
        return paths
    curves = []
    for i, e in enumerate(evals):
        label = f"{e.config_id} {e.representation} {e.loss}"
        curves.append(Curve(label, e.rot_errors(), e.t_errors(), color=f"C{i % 10}"))
        if e.has_icp:
            curves.append(
                Curve(
                    label + " + ICP",
                    e.rot_errors(True),
                    e.t_errors(True),
                    dashed=True,
                    color=f"C{i % 10}",
                )
            )
    plot_accuracy_curves(curves, paths["curves"], title=title)
    risk = [
        RiskCurve(
            f"{e.config_id} {e.representation} {e.loss}" + (" + ICP" if e.has_icp else ""),
            np.array([r.confidence for r in e.results], dtype=np.float64),
            e.final_rot_errors(),
            threshold=e.threshold,
            color=f"C{i % 10}",
        )
        for i, e in enumerate(evals)
        if e.results
    ]
    if risk:
        plot_risk_coverage(risk, paths["risk_coverage"], title=title)
    else:
        paths.pop("risk_coverage")
    return paths
