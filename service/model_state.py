"""The served model: loaded once, in the background, warmed up, then read-only.

The app's lifespan starts :meth:`ModelSlot.start_loading`; the server already answers
while the checkpoint loads (``/healthz`` 200, ``/readyz`` and ``/predict`` 503), which
is what a container orchestrator's readiness probe needs. Loading builds one
:class:`binpose.predictor.Predictor` (the same one ``binpose predict`` uses) and runs
one warm-up inference on a synthetic scan at the network's input size (with the default
refinement, so ICP's first-call set-up is paid too); only then is the slot ``ready``.
A load that fails leaves the slot ``failed`` with the error, for good (``/healthz`` 503).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Literal

import numpy as np

from binpose.pose import RefineMode
from binpose.scans import scan_from_arrays
from service.workers import mark_ready

if TYPE_CHECKING:
    from binpose.data import InputSpec
    from binpose.predictor import Predictor
    from binpose.scans.types import Scan

__all__ = ["ModelSlot", "PredictorFactory", "ReloadError", "warmup_scan"]

log = logging.getLogger("service")

PredictorFactory = Callable[[], "Predictor"]
"""Builds the Predictor (runs in the loading thread); the default loads the checkpoint."""


def warmup_scan(input_spec: InputSpec) -> Scan:
    """A synthetic scan for the warm-up inference: a tilted plane facing the camera.

    Args:
        input_spec: the checkpoint's :class:`binpose.data.InputSpec`; the scan has twice
            its size (so the resize path runs), points around its mean depth (mm) and, for
            ``xyzi`` inputs, a gray intensity.

    Returns:
        A :class:`binpose.scans.Scan` with every pixel valid.
    """

    h, w = 2 * int(input_spec.height), 2 * int(input_spec.width)
    depth = float(input_spec.mean[2]) if float(input_spec.mean[2]) > 100 else 1200.0
    u, v = np.meshgrid(np.linspace(-300.0, 300.0, w), np.linspace(-200.0, 200.0, h))
    xyz = np.stack([u, v, depth + 0.1 * u], axis=-1).astype(np.float32)
    gray = np.full((h, w), 0.5, np.float32) if "i" in input_spec.channels else None
    return scan_from_arrays(xyz, gray, path="<warmup>/scan")


class ModelSlot:
    """Holds the Predictor and its state (``loading`` -> ``ready`` | ``failed``).

    Args:
        factory: builds the Predictor (in the loading thread).
        refine: the refinement used for the warm-up ("none" or "icp").
        torch_threads: torch intra-op threads to set before loading, and the ICP starts
            a refinement runs side by side (None: unchanged).
    """

    def __init__(
        self,
        factory: PredictorFactory,
        refine: RefineMode = "none",
        torch_threads: int | None = None,
    ) -> None:
        self._factory = factory
        self._refine = refine
        self._torch_threads = torch_threads
        self.status: Literal["loading", "ready", "failed"] = "loading"
        self.error: str | None = None
        self.predictor: Predictor | None = None
        self.load_ms = 0.0
        self.warmup_ms = 0.0
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._reload_lock = threading.Lock()

    def reload(self) -> Predictor:
        """Load the model again (the file replaced on disk), warm it up, then swap it in
        atomically; blocking (run it in a thread).

        Raises:
            ReloadError: the new file is unusable (the old model keeps serving), or another
                reload is running.
        """
        return _reload_impl(self)

    def start_loading(self) -> None:
        """Load in a daemon thread (a shutdown during loading is not held up by it)."""
        self._thread = threading.Thread(target=self._load, name="binpose-load", daemon=True)
        self._thread.start()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the load has ended (ready or failed); True when it has."""
        return self._ready.wait(timeout)

    def _load(self) -> None:
        try:
            if self._torch_threads is not None:
                import torch

                from binpose.refine.select import set_icp_threads

                torch.set_num_threads(int(self._torch_threads))
                set_icp_threads(int(self._torch_threads))  # the same share of the cores
            t0 = time.perf_counter()
            predictor = self._factory()
            t1 = time.perf_counter()
            predictor.predict(warmup_scan(predictor.input_spec), refine=self._refine)
            t2 = time.perf_counter()
            self.load_ms, self.warmup_ms = (t1 - t0) * 1e3, (t2 - t1) * 1e3
            self.predictor = predictor
            self.status = "ready"
            _publish_model(predictor)
            mark_ready()  # --workers N: /readyz counts the warm workers
            log.info(
                "model ready: %s (%s), loaded in %.0f ms, warm-up %.0f ms",
                predictor.checkpoint.path,
                predictor.checkpoint.fingerprint,
                self.load_ms,
                self.warmup_ms,
            )
        except Exception as exc:  # a bad checkpoint: report it, never crash the server
            self.error = f"{type(exc).__name__}: {exc}" if not str(exc) else str(exc)
            self.status = "failed"
            log.error("model could not be loaded: %s", self.error)
        finally:
            self._ready.set()


def _release_memory() -> None:
    """Collect the replaced model and hand freed heap pages back to the system (glibc's
    ``malloc_trim``; elsewhere a no-op), so a reload does not grow the process."""
    import ctypes
    import ctypes.util
    import gc

    gc.collect()
    name = ctypes.util.find_library("c")
    if name:
        try:
            trim = ctypes.CDLL(name).malloc_trim
        except (OSError, AttributeError):
            return
        trim(0)


def _publish_model(predictor: Predictor) -> None:
    """``binpose_model_info`` = 1 for the model now served (the previous one's cleared)."""
    from service.metrics import METRICS

    ckpt = predictor.checkpoint
    METRICS.model_info.clear()
    METRICS.model_info.labels(str(ckpt.path), ckpt.fingerprint, str(ckpt.config.name)).set(1)


class ReloadError(Exception):
    """A reload that left the old model serving (the message says why)."""


def _reload_impl(slot: ModelSlot) -> Predictor:
    if not slot._reload_lock.acquire(blocking=False):
        raise ReloadError("a reload is already running; wait for it")
    try:
        t0 = time.perf_counter()
        try:
            predictor = slot._factory()
            t1 = time.perf_counter()
            predictor.predict(warmup_scan(predictor.input_spec), refine=slot._refine)
        except Exception as exc:  # a bad file: the old model keeps serving
            raise ReloadError(str(exc) or type(exc).__name__) from None
        t2 = time.perf_counter()
        # one reference assignment: a request holds the predictor it started with, so
        # none sees a half-loaded model
        old = slot.predictor
        slot.predictor, slot.status, slot.error = predictor, "ready", None
        _publish_model(predictor)
        del old  # requests still holding it finish with it; then its memory goes back
        _release_memory()
        slot.load_ms, slot.warmup_ms = (t1 - t0) * 1e3, (t2 - t1) * 1e3
        log.info(
            "model reloaded: %s (%s)", predictor.checkpoint.path, predictor.checkpoint.fingerprint
        )
        return predictor
    finally:
        slot._reload_lock.release()


def default_torch_threads(max_concurrency: int) -> int:
    """CPU cores // concurrent inferences (>= 1): no oversubscription of the cores."""
    return max(1, (os.cpu_count() or 1) // max(1, int(max_concurrency)))
