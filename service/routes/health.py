"""``GET /healthz`` (the process is alive) and ``GET /readyz`` (the model is loaded and warm)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse

from service.schemas import ErrorResponse, HealthResponse, ReadyResponse
from service.state import LOADING_RETRY_AFTER_S, ServiceState, get_state
from service.workers import ready_workers

router = APIRouter(tags=["health"])

State = Annotated[ServiceState, Depends(get_state)]


@router.get(
    "/healthz",
    response_model=HealthResponse,
    summary="Liveness",
    responses={503: {"model": HealthResponse, "description": "the model failed to load"}},
)
def healthz(state: State) -> JSONResponse:
    """200 while the process serves (also while the model loads); 503 once loading the
    model has failed, since such a process can never become ready."""
    status = state.slot.status
    body = HealthResponse(status="failed" if status == "failed" else "ok", model=status)
    return JSONResponse(body.model_dump(), status_code=503 if status == "failed" else 200)


@router.get(
    "/readyz",
    response_model=ReadyResponse,
    summary="Readiness",
    responses={
        503: {
            "model": ReadyResponse,
            "description": "the model is loading or failed to load",
            "headers": {"Retry-After": {"schema": {"type": "string"}, "description": "seconds"}},
        },
        500: {"model": ErrorResponse},
    },
)
def readyz(state: State) -> JSONResponse:
    """200 once the model is loaded and warmed up with one inference (with ``--workers N``:
    in every worker, whichever one answers); 503 before."""
    slot = state.slot
    if state.draining:  # SIGTERM: drain_delay_s of 503 before the sockets close
        body = ReadyResponse(status="draining", detail="shutting down; finishing requests")
        return JSONResponse(body.model_dump(), status_code=503)
    if slot.status == "failed":
        body = ReadyResponse(status="failed", detail=f"the model could not be loaded: {slot.error}")
        return JSONResponse(body.model_dump(), status_code=503)
    detail = "loading and warming up the model"
    if slot.status == "ready" and slot.predictor is not None:
        workers = state.settings.workers
        warm = ready_workers()  # None with one worker
        if warm is None or warm >= workers:
            fingerprint = slot.predictor.checkpoint.fingerprint
            body = ReadyResponse(status="ready", fingerprint=fingerprint)
            return JSONResponse(body.model_dump())
        detail = f"{warm} of {workers} workers ready"  # a connection may reach a loading one
    body = ReadyResponse(status="loading", detail=detail)
    return JSONResponse(
        body.model_dump(), status_code=503, headers={"Retry-After": str(LOADING_RETRY_AFTER_S)}
    )
