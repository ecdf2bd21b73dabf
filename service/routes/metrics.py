"""``GET /metrics``: the Prometheus text format (:mod:`service.metrics`)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from service.metrics import render

router = APIRouter(tags=["metrics"])


@router.get(
    "/metrics",
    summary="Prometheus metrics",
    response_class=Response,
    responses={200: {"content": {"text/plain": {}}, "description": "exposition format"}},
)
def metrics() -> Response:
    """Requests by route and status, latency per stage, verified share, confidence, queue
    depth and rejections, the model's identity (every worker's, with --workers N)."""
    body, content_type = render()
    return Response(body, media_type=content_type)
