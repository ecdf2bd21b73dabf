"""The layout a review recording opens on.

Left, most of the width: the 3D view of the camera frame (scan points, annotated and
predicted bins). Right, top to bottom: the intensity image seen through the scanner's
pinhole camera (the boxes projected onto it), the error plots (rotation,
translation, annotation checks, as tabs) and the per-scan text entry. The time panel is
on the ``scan`` timeline, so scrubbing steps through the scans.
"""

from __future__ import annotations

from typing import Any

from binpose.viz import recording as paths

__all__ = ["review_blueprint"]


def review_blueprint(*, has_predictions: bool = True) -> Any:
    """The default ``rerun.blueprint.Blueprint`` of a review recording.

    Args:
        has_predictions: put the error plots first (else the annotation checks).
    """
    import rerun.blueprint as rrb

    plots = [
        rrb.TimeSeriesView(origin=paths.ROTATION_ERRORS, name="rotation error (deg)"),
        rrb.TimeSeriesView(origin=paths.TRANSLATION_ERRORS, name="translation error (mm)"),
        rrb.TimeSeriesView(origin="checks", name="annotation checks"),
    ]
    if not has_predictions:
        plots = plots[2:] + plots[:2]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin=paths.WORLD, name="scan and bins (camera frame, mm)"),
            rrb.Vertical(
                rrb.Spatial2DView(
                    origin=paths.CAMERA, name="intensity, boxes projected (scanner camera)"
                ),
                rrb.Tabs(*plots),
                rrb.TextDocumentView(origin=paths.INFO, name="scan"),
                row_shares=[3, 3, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=paths.TIMELINE),
    )
