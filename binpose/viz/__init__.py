"""Rerun recordings for reviewing annotations and predictions (``binpose view``).

- :func:`binpose.viz.pipeline.run_view`: review scans and write a recording + report.
- :class:`binpose.viz.recording.ReviewRecording`: the recording's layout, one ``scan``
  step per scan.
- :class:`binpose.viz.logger.PredictionLogger`: thread-safe background logging of served
  predictions (``binpose serve --rerun``).
- :mod:`binpose.viz.review`: per-scan checks, thresholds and the Markdown/CSV report.

Importing this package is cheap: rerun loads on first use (names resolve lazily).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from binpose._lazy import lazy_exports

__all__ = [
    "PredictionLogger",
    "ReviewRecording",
    "ReviewThresholds",
    "ScanReview",
    "ViewOptions",
    "ViewResult",
    "run_view",
]

if TYPE_CHECKING:  # pragma: no cover
    from binpose.viz.logger import PredictionLogger
    from binpose.viz.pipeline import ViewOptions, ViewResult, run_view
    from binpose.viz.recording import ReviewRecording
    from binpose.viz.review import ReviewThresholds, ScanReview

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "PredictionLogger": ".logger",
        "ReviewRecording": ".recording",
        "ReviewThresholds": ".review",
        "ScanReview": ".review",
        "ViewOptions": ".pipeline",
        "ViewResult": ".pipeline",
        "run_view": ".pipeline",
    },
)
