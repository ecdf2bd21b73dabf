"""``GET /model``: what is loaded (checkpoint, config, representation, input spec, metrics)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends

from binpose.jsontypes import JsonDict
from binpose.pretrained import is_shipped_model
from service.errors import ServiceError
from service.model_state import ReloadError
from service.schemas import ErrorResponse, ModelInfo, finite_json
from service.state import ServiceState, get_state, ready_predictor

router = APIRouter(tags=["model"])


def model_info(state: ServiceState) -> JsonDict:
    """The :class:`ModelInfo` fields of the loaded model (raises 503 when not ready)."""
    predictor = ready_predictor(state)
    ckpt = predictor.checkpoint
    rep = predictor.representation
    settings = state.settings
    return {
        "status": state.slot.status,
        "checkpoint": str(ckpt.path),
        "pretrained": is_shipped_model(ckpt.path),
        "fingerprint": ckpt.fingerprint,
        "config": ckpt.config_dict,
        "representation": {
            "name": rep.name,
            "label": rep.label,
            "dim": int(rep.dim),
            "binned": bool(getattr(rep, "binned", False)),
        },
        "input_spec": predictor.input_spec.to_dict(),
        "symmetry": predictor.symmetry.to_dict(),
        "model_kwargs": ckpt.model_kwargs,
        "metrics": finite_json(ckpt.metrics),
        "meta": finite_json(ckpt.meta),
        "device": str(predictor.device),
        "refine_default": predictor.refine,
        "load_ms": state.slot.load_ms,
        "warmup_ms": state.slot.warmup_ms,
        "limits": {
            "max_upload_bytes": settings.max_upload_bytes,
            "max_image_pixels": settings.max_image_pixels,
            **(state.runner.stats() if state.runner is not None else {}),
        },
    }


@router.get(
    "/model",
    response_model=ModelInfo,
    summary="The loaded model",
    responses={503: {"model": ErrorResponse, "description": "the model is not ready"}},
)
def get_model(state: Annotated[ServiceState, Depends(get_state)]) -> JsonDict:
    """The checkpoint the service answers with: its fingerprint, rotation config and
    representation, the network's input spec (size, channels, normalisation), symmetry
    group, training metrics and meta, plus the service's limits and counters."""
    return model_info(state)


@router.post(
    "/model/reload",
    response_model=ModelInfo,
    summary="Load the model file again and swap it in",
    responses={
        422: {"model": ErrorResponse, "description": "the file is unusable; the old model serves"},
        409: {"model": ErrorResponse, "description": "another reload is running"},
        503: {"model": ErrorResponse, "description": "the model is not ready"},
    },
)
async def reload_model(state: Annotated[ServiceState, Depends(get_state)]) -> JsonDict:
    """Read the configured checkpoint again (replaced on disk), warm it up and swap it in
    at once: requests in flight finish with the old model, later ones get the new one. A
    bad file leaves the old model serving and answers 422 naming the problem."""
    from starlette.concurrency import run_in_threadpool

    ready_predictor(state)  # a model that never loaded is not reloaded: 503
    if state.settings.workers > 1:
        raise ServiceError(
            409,
            f"reload: the server runs {state.settings.workers} worker processes and this "
            "request reaches one of them; restart the server to change the model",
        )
    try:
        await run_in_threadpool(state.slot.reload)
    except ReloadError as exc:
        busy = "already running" in str(exc)
        raise ServiceError(409 if busy else 422, f"reload: {exc}") from None
    return model_info(state)
