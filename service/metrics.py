"""``GET /metrics``: the service's Prometheus metrics (prometheus-client).

What an operator watches (every name prefixed ``binpose_``):

- ``requests_total{route, status}`` and ``request_seconds{route}`` (a histogram);
- ``stage_seconds{stage}``: decode, preprocess, inference (the network), icp (the
  refinement of the hypotheses and their selection) and verify (every pose checked against
  the scan) of each answered ``POST /predict``;
- ``poses_total{verified}``: answered poses, verified or not (the verified share is
  ``rate(binpose_poses_total{verified="true"}[5m]) / rate(binpose_poses_total[5m])``),
  and ``confidence`` (a histogram of the calibrated confidence);
- ``queue_depth`` (jobs running or waiting for an inference slot) and
  ``rejected_total{reason}`` (503s: ``busy``, ``not_ready``);
- ``model_info{checkpoint, fingerprint, config}`` = 1 for the model each worker serves.

With ``--workers N`` each worker is its own process: ``binpose serve`` then sets
``PROMETHEUS_MULTIPROC_DIR`` (a fresh folder) before the workers start, every worker writes
its samples there, and ``/metrics`` (answered by any worker) sums them (prometheus-client's
multiprocess mode; gauges as ``livesum``).
"""

from __future__ import annotations

import os
from typing import Any

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
)

__all__ = ["CONTENT_TYPE_LATEST", "METRICS", "ServiceMetrics", "render"]

MULTIPROC_ENV = "PROMETHEUS_MULTIPROC_DIR"
_LATENCY = (0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0)


class ServiceMetrics:
    """The metrics of one process (see the module docstring)."""

    def __init__(self, registry: CollectorRegistry | None = None) -> None:
        kw: dict[str, Any] = {"registry": registry} if registry is not None else {}
        self.requests = Counter(
            "binpose_requests", "HTTP requests by route and status", ["route", "status"], **kw
        )
        self.request_seconds = Histogram(
            "binpose_request_seconds", "request latency", ["route"], buckets=_LATENCY, **kw
        )
        self.stage_seconds = Histogram(
            "binpose_stage_seconds",
            "POST /predict time per stage (decode, preprocess, inference, icp, verify)",
            ["stage"],
            buckets=_LATENCY,
            **kw,
        )
        self.poses = Counter("binpose_poses", "answered poses", ["verified"], **kw)
        self.confidence = Histogram(
            "binpose_confidence",
            "calibrated confidence of answered poses",
            buckets=tuple(k / 10 for k in range(1, 11)),
            **kw,
        )
        self.queue_depth = Gauge(
            "binpose_queue_depth",
            "inference jobs running or waiting",
            multiprocess_mode="livesum",
            **kw,
        )
        self.rejected = Counter("binpose_rejected", "503 answers by reason", ["reason"], **kw)
        self.model_info = Gauge(
            "binpose_model_info",
            "the served model (1 per worker)",
            ["checkpoint", "fingerprint", "config"],
            multiprocess_mode="livesum",
            **kw,
        )

    def observe_request(self, route: str, status: int, seconds: float) -> None:
        # unknown paths share one label, so a scanner of URLs cannot grow the series
        label = route if route in _ROUTES else "other"
        self.requests.labels(label, str(status)).inc()
        self.request_seconds.labels(label).observe(seconds)

    def observe_pose(self, verified: bool, confidence: float | None, timing_ms: dict) -> None:
        self.poses.labels("true" if verified else "false").inc()
        if confidence is not None and confidence == confidence:
            self.confidence.observe(float(confidence))
        for stage in ("decode", "preprocess", "inference", "icp", "verify"):
            if stage in timing_ms:
                self.stage_seconds.labels(stage).observe(float(timing_ms[stage]) / 1e3)


_ROUTES = frozenset(
    {"/predict", "/healthz", "/readyz", "/model", "/model/reload", "/bins", "/metrics",
     "/docs", "/openapi.json"}
)  # fmt: skip

METRICS = ServiceMetrics()
"""The process's metrics (prometheus-client's default registry)."""


def render() -> tuple[bytes, str]:
    """The exposition text of every worker's metrics (multiprocess mode) or this one's."""
    if os.environ.get(MULTIPROC_ENV):
        from prometheus_client import multiprocess

        registry = CollectorRegistry()
        multiprocess.MultiProcessCollector(registry)
        return generate_latest(registry), CONTENT_TYPE_LATEST
    from prometheus_client import REGISTRY

    return generate_latest(REGISTRY), CONTENT_TYPE_LATEST
