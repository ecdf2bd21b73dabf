"""Review of annotated scans: per-scan checks, flags and the report beside a recording.

A :class:`ScanReview` collects what the recording shows of one scan (annotation facts,
corner/transform disagreement, each prediction source's pose and symmetry-aware errors)
and the flags that put a scan into the report. The checks and their thresholds
(:class:`ReviewThresholds`) are:

- ``all-invalid``: the scanner measured no pixel at all.
- ``corners-disagree``: the annotated box corners lie more than ``corner_tolerance_mm``
  (default 5 mm) from the corners the annotated transform implies (see
  :func:`binpose.viz.geometry.corner_disagreement_mm`). Consistent annotations agree to
  the rounding of the file (< 0.01 mm); a few mm is a sloppy click, more is a wrong file.
- ``far-rotation`` / ``far-translation``: a prediction source is further than
  ``rotation_error_deg`` (default 30 deg, symmetry-aware) or ``translation_error_mm``
  (default 100 mm) from the annotation. The network's mean error on the real set is about
  20 deg and 3-5 cm, ICP brings it below a degree, so beyond these thresholds either the
  scan is hard or the annotation is wrong: worth a look either way.
- ``prediction-failed``: a source could not predict (e.g. too few valid points).

Every estimate is a :class:`binpose.pose.Pose` (``PoseEstimate`` is that class under its
old name) whose ``source`` is the series label. Errors are :meth:`Pose.errors_to
<binpose.pose.Pose.errors_to>` (through :mod:`binpose.metrics`, the same functions
``binpose evaluate`` uses), so the recording, the report and the evaluation agree.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from binpose.io_utils import atomic_write_text
from binpose.jsontypes import JsonDict
from binpose.pose import Pose, PoseErrors

__all__ = [
    "PoseErrors",
    "PoseEstimate",
    "ReviewThresholds",
    "ScanReview",
    "report_paths",
    "scan_markdown",
    "write_report",
]


@dataclass(frozen=True)
class ReviewThresholds:
    """When a scan goes into the review report (see the module docstring).

    Attributes:
        corner_tolerance_mm: largest accepted corner/transform disagreement, mm.
        rotation_error_deg: largest accepted symmetry-aware rotation error, degrees.
        translation_error_mm: largest accepted translation error, mm.
    """

    corner_tolerance_mm: float = 5.0
    rotation_error_deg: float = 30.0
    translation_error_mm: float = 100.0

    def __post_init__(self) -> None:
        for name in ("corner_tolerance_mm", "rotation_error_deg", "translation_error_mm"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


PoseEstimate = Pose
"""One source's estimate of the bin pose in one scan: binpose's one
:class:`~binpose.pose.Pose` (the old name, kept for callers)."""


@dataclass
class ScanReview:
    """What the review knows about one scan.

    Attributes:
        path: the annotation (or positions EXR) path.
        synthetic: from the scene's flag file.
        has_annotation: whether the scan came with ``scan_NNN.txt``.
        det_fixed: the annotation was left-handed and its y column was negated.
        valid_fraction: share of pixels with a measurement, [0, 1].
        corner_disagreement_mm: see the module docstring; None without corners.
        box_source: where the drawn box came from (``"bin.stl"``, ``"corners"``, ``"default"``).
        estimates: the pose of each source that succeeded (``source`` = its series label).
        errors: per source label, the errors against the annotation (when annotated).
        failures: per source label, why it produced no pose.
        flags: the checks that failed (filled by :meth:`apply_thresholds`).
    """

    path: Path
    synthetic: bool = False
    has_annotation: bool = False
    det_fixed: bool = False
    valid_fraction: float = 0.0
    corner_disagreement_mm: float | None = None
    box_source: str = "default"
    estimates: list[Pose] = field(default_factory=list)
    errors: dict[str, PoseErrors] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)
    flags: list[str] = field(default_factory=list)

    @property
    def readable(self) -> bool:
        """False when the scan's files could not be read (``failures["read"]``)."""
        return "read" not in self.failures

    @property
    def name(self) -> str:
        """``scene/scan_NNN`` (the scan's short name)."""
        p = Path(self.path)
        stem = p.name.split(".")[0].removesuffix("_positions")
        return f"{p.parent.name}/{stem}"

    def add_estimate(self, estimate: Pose, truth: Pose | np.ndarray | None) -> None:
        """Record an estimate and, with an annotation (a :class:`Pose` or its (4, 4)
        transform, bin -> camera, mm), its errors."""
        self.estimates.append(estimate)
        if truth is not None:
            self.errors[estimate.source] = estimate.errors_to(truth)

    def apply_thresholds(self, thresholds: ReviewThresholds) -> list[str]:
        """Recompute :attr:`flags` from the checks; returns them."""
        flags: list[str] = []
        if self.valid_fraction <= 0.0:
            flags.append("all-invalid")
        d = self.corner_disagreement_mm
        if d is not None and d > thresholds.corner_tolerance_mm:
            flags.append(f"corners-disagree ({d:.1f} mm)")
        for source, err in self.errors.items():
            if err.rotation_deg > thresholds.rotation_error_deg:
                flags.append(f"far-rotation {source} ({err.rotation_deg:.1f} deg)")
            if err.translation_mm > thresholds.translation_error_mm:
                flags.append(f"far-translation {source} ({err.translation_mm:.1f} mm)")
        for source, message in self.failures.items():
            flags.append(f"prediction-failed {source} ({message})")
        for est in self.estimates:
            if est.verified is False:
                flags.append(f"unverified {est.source} ({est.unverified_reason})")
        self.flags = flags
        return flags

    @property
    def unverified(self) -> bool:
        """True when an estimate was judged and not verified."""
        return any(est.verified is False for est in self.estimates)

    def worst_error(self) -> tuple[str, PoseErrors] | None:
        """The source with the largest rotation error (ties: translation), or None."""
        if not self.errors:
            return None
        return max(self.errors.items(), key=lambda kv: (kv[1].rotation_deg, kv[1].translation_mm))

    def badness(self) -> tuple[float, float, float]:
        """Sort key of ``--worst`` and of the report (larger = worse).

        Scans whose prediction failed or that hold no valid pixel come first (infinite);
        then unverified poses before verified ones (a robot must not act on them; without
        an annotation this is all there is to go by), least confident first; then the
        largest rotation error over the sources (deg, ties by translation mm); without
        predictions, the corner/transform disagreement (mm).
        """
        if self.failures or self.valid_fraction <= 0.0:
            return (math.inf, math.inf, math.inf)
        judged = [
            e.confidence
            for e in self.estimates
            if e.verified is not None and e.confidence is not None
        ]
        first = (1.0 if self.unverified else 0.0) + (1.0 - min(judged) if judged else 0.0)
        worst = self.worst_error()
        if worst is not None:
            return (first, worst[1].rotation_deg, worst[1].translation_mm)
        d = self.corner_disagreement_mm
        return (first, d if d is not None else -math.inf, 0.0)


def _fmt(x: float | None, digits: int = 2) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _fill_text(fill: JsonDict | None) -> str:
    """``, fill 0.42 (empty)`` for a pose's fill, or "" without one."""
    if fill is None:
        return ""
    if fill.get("level") is None:
        return ", fill unknown (floor region out of view)"
    flags = [n for n in ("empty", "overfilled") if fill.get(n)]
    return f", fill {fill['level']:.2f}" + (f" ({', '.join(flags)})" if flags else "")


def scan_markdown(review: ScanReview, thresholds: ReviewThresholds) -> str:
    """The per-scan text entry of the recording (Markdown)."""
    lines = [
        f"### {review.name}",
        "",
        "| | |",
        "|---|---|",
        f"| file | `{review.path}` |",
        f"| data | {'synthetic' if review.synthetic else 'real'} |",
        f"| valid pixels | {100.0 * review.valid_fraction:.1f} % |",
    ]
    if review.has_annotation:
        det = (
            "yes: the file's rotation is left-handed (det = -1); y column negated"
            if (review.det_fixed)
            else "no"
        )
        lines.append(f"| det fixed | {det} |")
        d = review.corner_disagreement_mm
        corner = (
            "no corners in the file"
            if d is None
            else f"{d:.2f} mm (tolerance {thresholds.corner_tolerance_mm:g} mm)"
        )
        lines.append(f"| corners vs transform | {corner} |")
    else:
        lines.append("| annotation | none |")
    lines.append(f"| box from | {review.box_source} |")
    if review.estimates or review.failures:
        lines += [
            "",
            "| source | rotation error (deg) | translation error (mm) | refined | confidence "
            "| verified |",
        ]
        lines.append("|---|---|---|---|---|---|")
        for est in review.estimates:
            err = review.errors.get(est.source)
            rot = _fmt(err.rotation_deg) if err else "n/a"
            trans = _fmt(err.translation_mm, 1) if err else "n/a"
            conf = _fmt(est.confidence, 3) if est.confidence is not None else ""
            ver = "" if est.verified is None else ("yes" if est.verified else "**no**")
            lines.append(
                f"| {est.source} | {rot} | {trans} | {'yes' if est.refined else 'no'} | "
                f"{conf} | {ver} |"
            )
        for source, message in review.failures.items():
            lines.append(f"| {source} | failed: {message} | | | | |")
        lines += [
            f"- {est.source}: bin {est.bin['name']}" + _fill_text(est.fill)
            for est in review.estimates
            if est.bin is not None
        ]
    lines += ["", "**flags:** " + ("; ".join(review.flags) if review.flags else "none")]
    return "\n".join(lines) + "\n"


REPORT_COLUMNS = (
    "scan",
    "path",
    "synthetic",
    "det_fixed",
    "valid_fraction",
    "corner_disagreement_mm",
    "worst_source",
    "rotation_error_deg",
    "translation_error_mm",
    "flags",
)


def report_paths(recording_path: str | Path) -> tuple[Path, Path]:
    """``(markdown, csv)`` report paths beside a recording: ``X.rrd`` -> ``X.md``, ``X.csv``."""
    p = Path(recording_path)
    return p.with_suffix(".md"), p.with_suffix(".csv")


def write_report(
    reviews: Sequence[ScanReview],
    markdown_path: str | Path,
    csv_path: str | Path,
    thresholds: ReviewThresholds,
    *,
    recording: str | None = None,
) -> list[ScanReview]:
    """Write the report of the flagged scans, as Markdown and CSV (both atomic).

    Args:
        reviews: every reviewed scan (flags already applied).
        markdown_path: the ``.md`` to write.
        csv_path: the ``.csv`` to write: one row per flagged scan, columns
            :data:`REPORT_COLUMNS`, flags joined with ``"; "``.
        thresholds: the thresholds used (stated in the Markdown).
        recording: where the recording went, for the Markdown's header.

    Returns:
        The flagged reviews, worst first.
    """
    flagged = sorted((r for r in reviews if r.flags), key=lambda r: r.badness(), reverse=True)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(REPORT_COLUMNS)
    rows = []
    for r in flagged:
        worst = r.worst_error()
        known = r.readable
        row = [
            r.name,
            str(r.path),
            int(r.synthetic) if known else "",
            int(r.det_fixed) if known else "",
            f"{r.valid_fraction:.4f}" if known else "",
            _fmt(r.corner_disagreement_mm, 3),
            worst[0] if worst else "",
            _fmt(worst[1].rotation_deg, 3) if worst else "",
            _fmt(worst[1].translation_mm, 3) if worst else "",
            "; ".join(r.flags),
        ]
        writer.writerow(row)
        rows.append(row)
    atomic_write_text(csv_path, buf.getvalue())

    md = [
        "# binpose review",
        "",
        f"{len(flagged)} of {len(reviews)} scans look wrong"
        + (f" (recording: `{recording}`)." if recording else "."),
        "",
        "Thresholds: corners vs transform > "
        f"{thresholds.corner_tolerance_mm:g} mm; rotation error > "
        f"{thresholds.rotation_error_deg:g} deg (symmetry-aware); translation error > "
        f"{thresholds.translation_error_mm:g} mm; no valid pixel; prediction failed; "
        "pose not verified. Unverified poses are listed first, least confident first.",
        "",
    ]
    if flagged:
        md += [
            "| scan | data | det fixed | valid | corners (mm) | worst source | rot (deg) "
            "| trans (mm) | flags |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r, row in zip(flagged, rows, strict=True):
            data, det, valid = ("synthetic" if r.synthetic else "real"), "?", "?"
            if r.readable:
                det = "yes" if r.det_fixed else "no"
                valid = f"{100 * r.valid_fraction:.0f} %"
            else:
                data = det = "?"
            md.append(
                f"| `{r.name}` | {data} | {det} | {valid} | "
                f"{row[5]} | {row[6]} | {row[7]} | {row[8]} | {'; '.join(r.flags)} |"
            )
        md += ["", "Files:", ""] + [f"- `{r.path}`" for r in flagged]
    atomic_write_text(markdown_path, "\n".join(md) + "\n")
    return flagged
