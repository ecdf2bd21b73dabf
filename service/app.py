"""The app factory: ``create_app(settings)`` -> a FastAPI app serving one checkpoint.

Routes: ``POST /predict`` (:mod:`service.routes.predict`), ``GET /healthz``,
``GET /readyz`` (:mod:`service.routes.health`), ``GET /model``
(:mod:`service.routes.model`), the OpenAPI schema at ``/openapi.json`` and its docs at
``/docs``.

The lifespan builds the long-lived objects and keeps them on ``app.state.service``
(:class:`service.state.ServiceState`): the model slot, whose loading and warm-up run in a
background thread so that the server answers ``/healthz`` and a 503 ``/readyz`` at once;
the bounded inference pool; and, with ``settings.rerun``, the rerun prediction logger. On
shutdown the pool finishes its running jobs and the logger finalises its recording.

For uvicorn's ``--factory`` (and ``--workers N``), :func:`create_app_from_env` builds the
app from the ``BINPOSE_*`` environment.
"""

from __future__ import annotations

import logging
import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI

from binpose import __version__
from binpose.frames import load_extrinsic
from binpose.predictor import Predictor
from binpose.pretrained import PRETRAINED
from service.access import RequestContextMiddleware, TokenAuthMiddleware
from service.errors import install_error_handlers
from service.inference import InferenceRunner
from service.limits import BodySizeLimitMiddleware
from service.model_state import ModelSlot, PredictorFactory, default_torch_threads
from service.routes import bins, health, metrics, model, predict
from service.settings import Settings
from service.state import ServiceState
from service.workers import mark_gone

__all__ = ["create_app", "create_app_from_env"]

log = logging.getLogger("service")

DESCRIPTION = """\
6D pose of an industrial bin from one structured scan (PhoXi-class: per-pixel XYZ in mm in
the camera frame + gray intensity), in the file format of the bin dataset of Gajdosech et
al. `POST /predict` takes the scan's positions EXR (+ intensity PNG) or an .npy/.npz array
and answers `R_cam_bin` (bin -> camera), the translation in mm, the 4x4 transform, the
quaternion (x, y, z, w) and the symmetric equivalent. Bad input gets a 4xx naming the field
and the problem; an unready or overloaded server answers 503 with Retry-After.
"""


def _default_factory(settings: Settings) -> PredictorFactory:
    def load() -> Predictor:

        # no checkpoint configured: the pretrained model shipped with binpose
        return Predictor.from_checkpoint(
            settings.checkpoint or PRETRAINED, device=settings.device, refine=settings.refine
        )

    return load


def _drain_on_signals(state: ServiceState) -> None:
    """On SIGTERM/SIGINT mark the service draining (``/readyz`` 503) for
    ``settings.drain_delay_s`` seconds, still serving, then let uvicorn's own handler
    run: it stops accepting, finishes the requests in flight (bounded by its
    graceful-shutdown timeout) and runs the lifespan's shutdown. A second signal during the
    delay goes to uvicorn at once. Only in the main thread, where uvicorn installed its
    handlers (a TestClient runs the lifespan elsewhere)."""
    import asyncio
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    loop = asyncio.get_running_loop()
    delay = float(state.settings.drain_delay_s)
    for sig in (signal.SIGTERM, signal.SIGINT):
        previous = signal.getsignal(sig)
        if not callable(previous):
            continue

        def handler(signum: int, frame: object, previous: Any = previous) -> None:
            if state.draining or delay <= 0:
                state.draining = True
                previous(signum, frame)
                return
            state.draining = True
            log.info(
                "signal %d: draining (readyz 503) for %.1f s, then finishing requests in flight",
                signum,
                delay,
            )
            loop.call_later(delay, previous, signum, frame)

        signal.signal(sig, handler)


def create_app(
    settings: Settings | None = None, *, predictor_factory: PredictorFactory | None = None
) -> FastAPI:
    """Build the service's FastAPI app.

    Args:
        settings: the configuration; None reads ``BINPOSE_*`` from the environment.
        predictor_factory: builds the :class:`binpose.predictor.Predictor` in the loading
            thread; None loads ``settings.checkpoint`` with ``Predictor.from_checkpoint``.

    Returns:
        The app; the model loads when its lifespan starts (uvicorn, ``TestClient``).
    """
    settings = settings or Settings()
    # OpenCV refuses images beyond this many pixels before allocating them (read once, at
    # OpenCV's first decode): a small upload cannot claim a huge EXR.
    os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(settings.max_image_pixels))
    factory = predictor_factory or _default_factory(settings)
    threads = settings.torch_threads or default_torch_threads(settings.max_concurrency)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        state = ServiceState(settings, ModelSlot(factory, settings.refine, threads))
        state.runner = InferenceRunner(settings.max_concurrency, settings.max_queue)

        state.output_frame = load_extrinsic(settings.extrinsic, settings.units)
        if settings.rerun:
            from binpose.viz.logger import PredictionLogger

            state.logger = PredictionLogger(settings.rerun)
            log.info("logging served predictions to rerun: %s", settings.rerun)
        app.state.service = state
        _drain_on_signals(state)
        state.slot.start_loading()
        try:
            yield
        finally:
            state.runner.close()
            mark_gone()
            if os.environ.get("PROMETHEUS_MULTIPROC_DIR"):  # this worker's live gauges end
                from prometheus_client import multiprocess

                multiprocess.mark_process_dead(os.getpid())
            if state.logger is not None:
                state.logger.close()
                log.info(
                    "rerun logger closed: %d logged, %d dropped, %d failed",
                    state.logger.logged,
                    state.logger.dropped,
                    state.logger.failed,
                )

    app = FastAPI(
        title="binpose",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    app.add_middleware(BodySizeLimitMiddleware, max_bytes=settings.max_upload_bytes)
    token = settings.token()
    if token is not None:  # added after the size limit: it runs before it
        app.add_middleware(TokenAuthMiddleware, token=token)
    app.add_middleware(RequestContextMiddleware)  # outermost: ids on every answer, 401s too
    install_error_handlers(app, settings.max_upload_bytes)
    app.include_router(health.router)
    app.include_router(model.router)
    app.include_router(predict.router)
    app.include_router(bins.router)
    app.include_router(metrics.router)
    return app


def create_app_from_env() -> FastAPI:
    """The app with settings from the environment (``uvicorn --factory`` entry point)."""
    return create_app(Settings())
