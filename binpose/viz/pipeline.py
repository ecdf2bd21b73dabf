"""``binpose view`` as a function: review scans, write the recording and the report.

Flow: each scan is read (:func:`binpose.scans.read_scan`), checked (validity, corners vs
transform), run through every prediction source and compared with its annotation
(:mod:`binpose.metrics`); then it is logged as one step of the ``scan`` timeline. With
``worst=K`` every scan is reviewed first and only the K worst are logged, worst first
(a second read of those K scans, so memory stays at one scan at a time).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from binpose.errors import BinposeError, DataRootError
from binpose.refine.bin_model import DEFAULT_BOX_BOUNDS_MM
from binpose.scans.reader import read_scan
from binpose.scans.stl import read_stl_vertices
from binpose.scans.types import Scan
from binpose.viz.blueprint import review_blueprint
from binpose.viz.geometry import BinBox, bounds_from_corners, corner_disagreement_mm
from binpose.viz.recording import ReviewRecording, open_stream
from binpose.viz.review import ReviewThresholds, ScanReview, report_paths, write_report
from binpose.viz.sources import PoseSource

__all__ = ["SceneBins", "ViewOptions", "ViewResult", "review_scan", "run_view"]


@dataclass
class ViewOptions:
    """What ``binpose view`` writes (defaults are the CLI's).

    Attributes:
        out: the ``.rrd`` to write, or None (only stream).
        spawn: also stream to a newly spawned viewer.
        connect: also stream to a viewer at ``host:port`` / a ``rerun+http`` URL.
        report: base path of the report (``.md`` and ``.csv`` are added); default: beside
            ``out`` (``review.rrd`` -> ``review.md``, ``review.csv``), else ``./review``.
        worst: log only the K worst scans, worst first (see ``ScanReview.badness``).
        every: take every N-th scan (before predicting).
        max_points: point budget per scan.
        show_symmetric: also draw the annotation's symmetric equivalent.
        thresholds: the review report's thresholds.
        progress: show a tqdm progress bar.
        application_id: rerun application id.
    """

    out: Path | None = Path("review.rrd")
    spawn: bool = False
    connect: str | None = None
    report: Path | None = None
    worst: int | None = None
    every: int = 1
    max_points: int = 50_000
    show_symmetric: bool = False
    thresholds: ReviewThresholds = field(default_factory=ReviewThresholds)
    progress: bool = True
    application_id: str = "binpose_view"

    def __post_init__(self) -> None:
        if self.every < 1:
            raise ValueError(f"every must be >= 1, got {self.every}")
        if self.worst is not None and self.worst < 1:
            raise ValueError(f"worst must be >= 1, got {self.worst}")
        if self.max_points < 1:
            raise ValueError(f"max_points must be >= 1, got {self.max_points}")
        if self.out is None and not self.spawn and self.connect is None:
            raise ValueError("nothing to write to: give out, spawn or connect")

    def report_base(self) -> Path:
        if self.report is not None:
            return Path(self.report)
        return Path(self.out) if self.out is not None else Path("review.rrd")


@dataclass
class ViewResult:
    """What :func:`run_view` did.

    Attributes:
        recording: the ``.rrd`` written, or None.
        report_markdown: the Markdown report.
        report_csv: the CSV report.
        reviews: every reviewed scan, in input order.
        logged: the reviews logged, in step order.
        flagged: the reviews in the report, worst first.
    """

    recording: Path | None
    report_markdown: Path
    report_csv: Path
    reviews: list[ScanReview]
    logged: list[ScanReview]
    flagged: list[ScanReview]


class SceneBins:
    """The bin box of each scene: from ``bin.stl`` when present (cached per folder)."""

    def __init__(self) -> None:
        self._cache: dict[Path, tuple[np.ndarray, np.ndarray, Path] | str | None] = {}
        self._lock = threading.Lock()

    def stl(self, scene_dir: Path) -> tuple[np.ndarray, np.ndarray, Path] | str | None:
        """The scene's ``bin.stl``: ``(bounds (2, 3) mm, triangle soup (3F, 3) float32,
        path)``, the reason it is unusable (str), or None when the scene has none."""

        scene_dir = Path(scene_dir)
        with self._lock:
            if scene_dir in self._cache:
                return self._cache[scene_dir]
        path = scene_dir / "bin.stl"
        value: tuple[np.ndarray, np.ndarray, Path] | str | None = None
        if path.is_file():
            try:
                v = read_stl_vertices(path)
                if not np.isfinite(v).all():
                    raise BinposeError(f"{path}: STL holds non-finite coordinates")
                value = (np.stack([v.min(axis=0), v.max(axis=0)]), v.astype(np.float32), path)
            except BinposeError as exc:
                value = f"bin.stl unusable: {exc}"
        with self._lock:
            self._cache[scene_dir] = value
        return value

    def box_for(self, scan: Scan) -> BinBox:
        """The scan's box: ``bin.stl`` bounds, else the annotated corners, else the default
        (the dataset's grey box, :data:`binpose.refine.bin_model.DEFAULT_BOX_BOUNDS_MM`)."""

        in_memory = str(scan.path).startswith("<")  # scan_from_arrays: no scene folder
        stl = None if in_memory else self.stl(scan.scene_dir)
        if isinstance(stl, tuple):
            return BinBox(bounds=stl[0], source="bin.stl", mesh_vertices=stl[1], mesh_path=stl[2])
        note = f" ({stl})" if isinstance(stl, str) else ""
        if scan.corners is not None and scan.T_cam_bin is not None:
            bounds = bounds_from_corners(scan.corners, scan.T_cam_bin)
            return BinBox(bounds, source="corners" + note)
        default = np.asarray(DEFAULT_BOX_BOUNDS_MM, dtype=np.float64).T
        return BinBox(default, source="default (grey box)" + note)


def review_scan(
    scan: Scan,
    sources: Sequence[PoseSource],
    thresholds: ReviewThresholds,
    box: BinBox,
) -> ScanReview:
    """Check one scan and run every source on it.

    Args:
        scan: the scan (with its annotation when it has one).
        sources: the prediction sources.
        thresholds: for the flags.
        box: the scan's bin box (its ``bin.stl`` bounds feed the corner check).

    Returns:
        The :class:`ScanReview` with flags applied.
    """
    review = ScanReview(
        path=Path(scan.path),
        synthetic=bool(scan.synthetic),
        has_annotation=scan.T_cam_bin is not None,
        det_fixed=bool(scan.det_fixed),
        valid_fraction=scan.valid_fraction,
        box_source=box.source,
    )
    if scan.corners is not None and scan.T_cam_bin is not None:
        transforms = [scan.T_cam_bin]
        if scan.T_cam_bin_original is not None:
            transforms.insert(0, scan.T_cam_bin_original)
        bounds = box.bounds if box.source == "bin.stl" else None  # corners: no independent box
        review.corner_disagreement_mm = corner_disagreement_mm(scan.corners, transforms, bounds)
    for source in sources:
        try:
            estimates = source.estimate(scan)
        except BinposeError as exc:
            for label in source.labels:
                review.failures[label] = str(exc)
            continue
        for est in estimates:
            review.add_estimate(est, scan.T_cam_bin)
    review.apply_thresholds(thresholds)
    return review


def _load(item: object) -> Scan:
    if isinstance(item, Scan):
        return item
    return read_scan(Path(str(item)))


def _prefetch(items: Sequence[object], order: Sequence[int], depth: int = 2):
    """Yield ``(i, scan or BinposeError)`` for ``i`` in ``order``, reading ahead.

    One reader thread keeps up to ``depth`` scans in flight, so decoding the next EXR
    (OpenCV releases the GIL) overlaps predicting and logging the current one; memory
    stays at ``depth + 1`` scans.
    """
    from concurrent.futures import Future, ThreadPoolExecutor

    def load(i: int) -> Scan | BinposeError:
        try:
            return _load(items[i])
        except BinposeError as exc:
            return exc

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="binpose-view-read") as pool:
        pending: list[tuple[int, Future]] = []
        queue = iter(order)
        for i in queue:
            pending.append((i, pool.submit(load, i)))
            if len(pending) > depth:
                break
        while pending:
            i, fut = pending.pop(0)
            nxt = next(queue, None)
            if nxt is not None:
                pending.append((nxt, pool.submit(load, nxt)))
            yield i, fut.result()


def _unreadable(item: object, exc: BinposeError) -> ScanReview:
    review = ScanReview(path=Path(str(item)))
    review.failures["read"] = str(exc)
    review.flags = [f"unreadable ({exc})"]
    return review


ReviewItem = Callable[[int, "Scan | BinposeError"], tuple["Scan | None", ScanReview]]
"""Reviews item ``i`` once loaded: ``(the scan, or None when unreadable; its review)``."""

LogStep = Callable[["Scan", ScanReview], None]
"""Logs one reviewed scan as the recording's next step."""


def run_view(
    scans: Sequence[object],
    sources: Sequence[PoseSource] = (),
    options: ViewOptions | None = None,
    *,
    on_step: Callable[[int, ScanReview], None] | None = None,
) -> ViewResult:
    """Review scans and write the recording and the report.

    Args:
        scans: scan paths (annotation ``.txt`` or positions EXR) or in-memory ``Scan``s,
            in display order.
        sources: prediction sources (checkpoints, prediction files).
        options: see :class:`ViewOptions`.
        on_step: called after each logged step with ``(step, review)``.

    Returns:
        A :class:`ViewResult`.

    Raises:
        DataRootError: no scans given.
    """

    opts = options or ViewOptions()
    items = list(scans)[:: opts.every]
    if not items:
        raise DataRootError("no scans to view")
    labels = [label for s in sources for label in s.labels]
    if len(set(labels)) != len(labels):
        raise ValueError(f"prediction source labels must be unique, got {labels}")
    bins = SceneBins()

    def review_item(i: int, scan: Scan | BinposeError) -> tuple[Scan | None, ScanReview]:
        if isinstance(scan, BinposeError):
            return None, _unreadable(items[i], scan)
        return scan, review_scan(scan, sources, opts.thresholds, bins.box_for(scan))

    logged: list[ScanReview] = []
    with contextlib.ExitStack() as stack:
        recording = _open_recording(opts, labels, stack)

        def log(scan: Scan, review: ScanReview) -> None:
            step = len(logged)
            recording.log_scan(step, scan, review, bins.box_for(scan))
            logged.append(review)
            if on_step is not None:
                on_step(step, review)

        if opts.worst is None:
            reviews = _review_in_order(items, review_item, log, opts.progress)
        else:
            reviews = _review_worst_first(items, review_item, log, opts.worst, opts.progress)
    return _write_report(opts, reviews, logged)


def _open_recording(
    opts: ViewOptions, labels: list[str], stack: contextlib.ExitStack
) -> ReviewRecording:
    """The recording's sinks (file, viewer) opened on ``stack``, and its layout."""

    rec = open_stream(
        opts.application_id,
        path=opts.out,
        spawn=opts.spawn,
        connect=opts.connect,
        blueprint=review_blueprint(has_predictions=bool(labels)),
        stack=stack,
    )
    return ReviewRecording(
        rec,
        labels,
        thresholds=opts.thresholds,
        max_points=opts.max_points,
        show_symmetric=opts.show_symmetric,
    )


def _bar(progress: bool) -> dict[str, Any]:
    """tqdm's arguments of the view's progress bars."""
    return {"unit": "scan", "disable": not progress, "dynamic_ncols": True}


def _review_in_order(
    items: Sequence[object], review_item: ReviewItem, log: LogStep, progress: bool
) -> list[ScanReview]:
    """One pass: review every scan and log each readable one, in input order."""
    from tqdm import tqdm

    reviews = []
    loads = _prefetch(items, range(len(items)))
    for i, loaded in tqdm(loads, total=len(items), desc="view", **_bar(progress)):
        scan, review = review_item(i, loaded)
        reviews.append(review)
        if scan is not None:
            log(scan, review)
    return reviews


def _review_worst_first(
    items: Sequence[object], review_item: ReviewItem, log: LogStep, worst: int, progress: bool
) -> list[ScanReview]:
    """Review every scan, then read the ``worst`` worst again and log them, worst first."""
    from tqdm import tqdm

    loads = _prefetch(items, range(len(items)))
    reviews = [
        review_item(i, loaded)[1]
        for i, loaded in tqdm(loads, total=len(items), desc="review", **_bar(progress))
    ]
    order = sorted(
        (i for i, r in enumerate(reviews) if r.readable),
        key=lambda i: reviews[i].badness(),
        reverse=True,
    )[:worst]
    for i, loaded in tqdm(
        _prefetch(items, order), total=len(order), desc="record", **_bar(progress)
    ):
        if isinstance(loaded, BinposeError):  # changed on disk since the first pass
            raise loaded
        log(loaded, reviews[i])
    return reviews


def _write_report(
    opts: ViewOptions, reviews: list[ScanReview], logged: list[ScanReview]
) -> ViewResult:
    """Write the report of the flagged scans beside the recording; the run's result."""
    md, csv_path = report_paths(opts.report_base())
    flagged = write_report(
        reviews,
        md,
        csv_path,
        opts.thresholds,
        recording=str(opts.out) if opts.out is not None else (opts.connect or "viewer"),
    )
    return ViewResult(
        recording=None if opts.out is None else Path(opts.out),
        report_markdown=md,
        report_csv=csv_path,
        reviews=reviews,
        logged=logged,
        flagged=flagged,
    )
