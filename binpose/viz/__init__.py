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

import importlib
from typing import Any

__all__ = [
    "PredictionLogger",
    "ReviewRecording",
    "ReviewThresholds",
    "ScanReview",
    "ViewOptions",
    "ViewResult",
    "run_view",
]

_WHERE = {
    "PredictionLogger": "binpose.viz.logger",
    "ReviewRecording": "binpose.viz.recording",
    "ReviewThresholds": "binpose.viz.review",
    "ScanReview": "binpose.viz.review",
    "ViewOptions": "binpose.viz.pipeline",
    "ViewResult": "binpose.viz.pipeline",
    "run_view": "binpose.viz.pipeline",
}


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'binpose.viz' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
