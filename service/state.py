"""What the app keeps on ``app.state.service`` and the dependencies that reach it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from fastapi import Request

from service.errors import ServiceError
from service.inference import InferenceRunner
from service.metrics import METRICS
from service.model_state import ModelSlot
from service.settings import Settings

if TYPE_CHECKING:
    from binpose.frames import OutputFrame
    from binpose.predictor import Predictor
    from binpose.viz.logger import PredictionLogger

__all__ = ["LOADING_RETRY_AFTER_S", "ServiceState", "get_state", "ready_predictor"]

LOADING_RETRY_AFTER_S = 2
"""Retry-After (s) while the model is still loading."""


@dataclass
class ServiceState:
    """The app's long-lived objects, built in the lifespan.

    Attributes:
        settings: the :class:`Settings` the app was built with.
        slot: the model (loading / ready / failed).
        runner: the bounded inference pool (None outside the lifespan).
        logger: the rerun :class:`binpose.viz.logger.PredictionLogger`, or None.
        output_frame: the :class:`binpose.frames.OutputFrame` of the answers' ``output``
            (None outside the lifespan).
        draining: set on SIGTERM/SIGINT: ``/readyz`` answers 503 while uvicorn finishes
            the requests in flight.
    """

    settings: Settings
    slot: ModelSlot
    runner: InferenceRunner | None = None
    logger: PredictionLogger | None = None
    output_frame: OutputFrame | None = None
    draining: bool = False


def get_state(request: Request) -> ServiceState:
    """FastAPI dependency: the app's :class:`ServiceState`."""
    state = getattr(request.app.state, "service", None)
    if state is None:  # the app is used without its lifespan
        raise ServiceError(503, "the service is not started (no lifespan has run)")
    return state


def ready_predictor(state: ServiceState) -> Predictor:
    """The Predictor, or a 503 (with Retry-After while loading) when it is not ready."""

    slot = state.slot
    if slot.status == "ready" and slot.predictor is not None and state.runner is not None:
        return slot.predictor
    METRICS.rejected.labels("not_ready").inc()
    if slot.status == "failed":
        raise ServiceError(503, f"the model could not be loaded: {slot.error}")
    raise ServiceError(
        503,
        "the model is still loading; retry shortly",
        headers={"Retry-After": str(LOADING_RETRY_AFTER_S)},
    )
