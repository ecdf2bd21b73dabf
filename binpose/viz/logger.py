"""Log served predictions to rerun, off the request path (``binpose serve --rerun``).

:class:`PredictionLogger` takes ``(scan, pose)`` pairs from any number of threads and
hands them to one background thread through a bounded queue; only that thread touches its
(dedicated) ``rerun.RecordingStream``, thins the points and logs them. ``log`` never
blocks: when the queue is full (the logger cannot keep up) the item is dropped and
counted, so a slow disk or viewer never slows the answers.

Each item is one step of the ``request`` timeline (in arrival order) and also carries the
wall-clock time on ``time``. Logged: the thinned scan points and intensity image
(:func:`binpose.viz.recording.log_scan_data`), the predicted bin frame and box under
``world/prediction``, the pose as text, and the confidence, valid-pixel share and timing
as scalars.

Example::

    logger = PredictionLogger("served.rrd")        # or "127.0.0.1:9876" for a live viewer
    logger.log(scan, pose)                          # from a request handler; returns at once
    logger.close()                                  # drains the queue, finalises the file
"""

from __future__ import annotations

import json
import logging
import queue
import re
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from binpose._deps import require
from binpose.refine.bin_model import DEFAULT_BOX_BOUNDS_MM
from binpose.viz.recording import grpc_url, log_bin, log_fill, log_scan_data, log_world

if TYPE_CHECKING:
    from binpose.scans.types import Scan

__all__ = ["PREDICTION", "REQUEST_TIMELINE", "LoggedPose", "PredictionLogger"]

log = logging.getLogger(__name__)

REQUEST_TIMELINE = "request"
TIME_TIMELINE = "time"
PREDICTION = "world/prediction"
POSE_TEXT = "pose"
CONFIDENCE = "stats/confidence"
VALID = "stats/valid_percent"
TIMING = "stats/timing_ms"

_STOP = object()


def _is_grpc_target(target: str) -> bool:
    return "://" in target or re.fullmatch(r"[A-Za-z0-9_.\-\[\]:]+:\d+", target) is not None


class LoggedPose(Protocol):
    """What :class:`PredictionLogger` logs: a :class:`binpose.pose.Pose`, or any object with
    ``R_cam_bin`` (3, 3) (bin -> camera) and ``t_cam_bin_mm`` (3,) mm.

    Of a :class:`~binpose.pose.Pose` the logger also logs ``refined`` (the label),
    ``to_dict()`` (the text), ``confidence``, ``valid_pixel_fraction`` (else the scan's)
    and ``timing_ms``; an object without them is logged without them.
    """

    @property
    def R_cam_bin(self) -> np.ndarray: ...

    @property
    def t_cam_bin_mm(self) -> np.ndarray: ...


class PredictionLogger:
    """Thread-safe, non-blocking logger of served predictions to a rerun recording.

    Args:
        target: an ``.rrd`` path (written as it goes, finalised by :meth:`close`, so a
            viewer can follow it live) or a viewer address (``host:port`` or a
            ``rerun+http://host:port/proxy`` URL).
        max_points: point budget per logged scan.
        queue_size: items waiting at most; beyond that :meth:`log` drops and counts.
        bounds_mm: (2, 3) box ``[min, max]`` drawn around the predicted frame (bin frame,
            mm), or (3, 2) ``((x0, x1), (y0, y1), (z0, z1))``; default: the grey box.
        axis_length_mm: length of the drawn frame's axes (mm).
        application_id: rerun application id.
    """

    def __init__(
        self,
        target: str | Path,
        *,
        max_points: int = 20_000,
        queue_size: int = 64,
        bounds_mm: np.ndarray | None = None,
        axis_length_mm: float = 150.0,
        application_id: str = "binpose_serve",
    ) -> None:
        require("rerun", "logging served predictions (--rerun)")
        import rerun as rr

        if max_points < 1 or queue_size < 1:
            raise ValueError(
                f"max_points and queue_size must be >= 1, got {max_points}, {queue_size}"
            )
        self.target = str(target)
        self.max_points = int(max_points)
        self.axis_length_mm = float(axis_length_mm)
        b = DEFAULT_BOX_BOUNDS_MM if bounds_mm is None else bounds_mm
        self.bounds = np.asarray(b, dtype=np.float64)
        if self.bounds.shape == (3, 2):
            self.bounds = self.bounds.T
        if self.bounds.shape != (2, 3):
            raise ValueError(f"bounds_mm must be (2, 3) [min, max], got {self.bounds.shape}")

        self._rec = rr.RecordingStream(application_id)
        if isinstance(target, str) and _is_grpc_target(target):
            self.path: Path | None = None
            self._rec.set_sinks(rr.GrpcSink(grpc_url(target)))
        else:
            self.path = Path(target)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._rec.set_sinks(rr.FileSink(str(self.path)))
        self._rec.set_log_time_enabled(False)
        log_world(self._rec, self.axis_length_mm)

        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()
        self._drained = threading.Condition(self._lock)
        self._next = 0
        self._queued = 0
        self._done = 0
        self._closed = False
        self.logged = 0
        self.dropped = 0
        self.failed = 0
        self.last_error: str | None = None
        self._thread = threading.Thread(target=self._run, name="binpose-rerun-logger", daemon=True)
        self._thread.start()

    # -- request side -------------------------------------------------------------------

    def log(self, scan: Scan, pose: LoggedPose, *, name: str | None = None) -> bool:
        """Queue one prediction for logging; returns at once.

        Args:
            scan: the scan predicted on (``xyz`` (H, W, 3) camera frame mm, ``valid``,
                ``intensity``); it must not be modified afterwards.
            pose: the :class:`binpose.pose.Pose` predicted (see :class:`LoggedPose`).
            name: a label for the request (e.g. the uploaded file name).

        Returns:
            True when queued, False when dropped (queue full or logger closed).
        """
        with self._lock:
            if self._closed:
                self.dropped += 1
                return False
            index = self._next
            self._next += 1
            try:
                self._queue.put_nowait((index, time.time(), scan, pose, name))
            except queue.Full:
                self.dropped += 1
                return False
            self._queued += 1
        return True

    def flush(self, timeout: float | None = None) -> bool:
        """Wait until every queued item is logged; True when drained within ``timeout`` s."""
        with self._drained:
            done = self._drained.wait_for(lambda: self._done >= self._queued, timeout)
        if done:
            self._rec.flush()
        return done

    def close(self, timeout: float = 30.0) -> None:
        """Log what is queued, stop the thread and finalise the file (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._queue.put(_STOP)  # after every queued item (FIFO); blocks only while full
        self._thread.join(timeout)
        self._rec.flush()
        self._rec.disconnect()

    def __enter__(self) -> PredictionLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- logger thread ------------------------------------------------------------------

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            try:
                self._log_item(*item)
                self.logged += 1
            except Exception as exc:  # one bad item must not stop the logger
                self.failed += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                log.warning("rerun logger: could not log a prediction: %s", self.last_error)
            finally:
                with self._drained:
                    self._done += 1
                    self._drained.notify_all()

    def _log_item(
        self, index: int, wall: float, scan: Scan, pose: LoggedPose, name: str | None
    ) -> None:
        import rerun as rr

        R = np.asarray(pose.R_cam_bin, dtype=np.float64)
        t = np.asarray(pose.t_cam_bin_mm, dtype=np.float64).reshape(-1)
        if (
            R.shape != (3, 3)
            or t.shape != (3,)
            or not (np.isfinite(R).all() and np.isfinite(t).all())
        ):
            raise ValueError(f"pose needs finite R (3, 3) and t (3,), got {R.shape}, {t.shape}")
        rec = self._rec
        rec.set_time(REQUEST_TIMELINE, sequence=index)
        rec.set_time(TIME_TIMELINE, timestamp=wall)
        log_scan_data(rec, scan, self.max_points)
        # a Pose has every field; a bare LoggedPose logs what it has
        label = "prediction" + (" (refined)" if getattr(pose, "refined", False) else "")
        log_bin(rec, PREDICTION, R, t, self.bounds, (255, 133, 27), label, self.axis_length_mm)
        fill = getattr(pose, "fill", None)
        if fill is not None and fill.get("level") is not None:
            log_fill(rec, f"{PREDICTION}/fill", fill)  # the grid on the rim, the level as text
        else:
            rec.log(f"{PREDICTION}/fill", rr.Clear(recursive=True))
        as_dict = (
            pose.to_dict()
            if hasattr(pose, "to_dict")
            else {
                "R_cam_bin": R.tolist(),
                "t_cam_bin_mm": t.tolist(),
            }
        )
        title = f"request {index}" + (f": {name}" if name else "")
        text = f"### {title}\n\n```json\n{json.dumps(as_dict, indent=1, default=str)}\n```\n"
        rec.log(POSE_TEXT, rr.TextDocument(text, media_type="text/markdown"))
        conf = getattr(pose, "confidence", None)
        if conf is not None:
            rec.log(CONFIDENCE, rr.Scalars(float(conf)))
        frac = getattr(pose, "valid_pixel_fraction", None)
        if frac is None:
            frac = scan.valid_fraction
        rec.log(VALID, rr.Scalars(100.0 * float(frac)))
        timing = getattr(pose, "timing_ms", None) or {}
        for key, value in timing.items():
            rec.log(f"{TIMING}/{key}", rr.Scalars(float(value)))
