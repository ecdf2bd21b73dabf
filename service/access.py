"""Access control, request ids and one JSON log line per request (pure ASGI middleware).

- :class:`TokenAuthMiddleware`: with a token configured (``BINPOSE_API_TOKEN``, or the file
  ``BINPOSE_API_TOKEN_FILE`` names, for Docker secrets), every route but ``/healthz`` and
  ``/readyz`` needs ``Authorization: Bearer <token>``; a missing or wrong one is a 401 with
  a ``WWW-Authenticate`` header (RFC 6750). Compared with :func:`hmac.compare_digest` (in
  constant time); the token never appears in a log line or an answer.
- :class:`RequestContextMiddleware`: every answer carries ``X-Request-ID`` (the client's,
  when it sent a usable one: 1-128 characters of letters, digits, ``.``, ``_``, ``-``;
  else a new one), and one JSON line per request goes to the ``service.access`` logger:
  the id, method, route, status, time, and what a route adds to ``scope["state"]
  ["log"]`` (the predict route: verified, confidence, per-stage timings). Never the
  scan's bytes, never a header's value other than the id.

Pure ASGI (no ``BaseHTTPMiddleware``) so uploads keep streaming.
"""

from __future__ import annotations

import hmac
import json
import logging
import re
import time
import uuid

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from binpose.jsontypes import JsonDict
from service.limits import send_json_error

__all__ = [
    "OPEN_PATHS",
    "REQUEST_ID_HEADER",
    "JsonFormatter",
    "RequestContextMiddleware",
    "TokenAuthMiddleware",
]

OPEN_PATHS = frozenset({"/healthz", "/readyz"})
"""Routes a load balancer or orchestrator probes without a token."""

REQUEST_ID_HEADER = "x-request-id"
_ID = re.compile(r"^[A-Za-z0-9._-]{1,128}$")

access_log = logging.getLogger("service.access")


class TokenAuthMiddleware:
    """Bearer-token access control for every route but :data:`OPEN_PATHS`.

    Args:
        app: the wrapped ASGI app.
        token: the secret; every request must send ``Authorization: Bearer <token>``.
    """

    def __init__(self, app: ASGIApp, token: str) -> None:
        if not token:
            raise ValueError("the API token must not be empty")
        self.app = app
        self._token = token.encode()

    def _allowed(self, scope: Scope) -> tuple[bool, str]:
        for name, value in scope.get("headers", []):
            if name == b"authorization":
                scheme, _, given = value.partition(b" ")
                if scheme.lower() != b"bearer" or not given.strip():
                    return False, "invalid_request"
                ok = hmac.compare_digest(given.strip(), self._token)
                return ok, "" if ok else "invalid_token"
        return False, ""

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("path") in OPEN_PATHS:
            await self.app(scope, receive, send)
            return
        ok, error = self._allowed(scope)
        if ok:
            await self.app(scope, receive, send)
            return
        challenge = 'Bearer realm="binpose"' + (f', error="{error}"' if error else "")
        detail = (
            "missing bearer token: send Authorization: Bearer <token>"
            if not error
            else "the bearer token is not valid"
        )
        scope.setdefault("state", {}).setdefault("log", {})["auth"] = error or "missing"
        challenge_header = [(b"www-authenticate", challenge.encode())]
        await send_json_error(send, 401, detail, "Authorization", challenge_header)


def request_id_of(scope: Scope) -> str:
    """The client's ``X-Request-ID`` when usable, else a new random one (32 hex digits)."""
    for name, value in scope.get("headers", []):
        if name == REQUEST_ID_HEADER.encode():
            text = value.decode("latin-1").strip()
            if _ID.match(text):
                return text
            break
    return uuid.uuid4().hex


class RequestContextMiddleware:
    """``X-Request-ID`` on every answer and one JSON access-log line per request."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        rid = request_id_of(scope)
        state = scope.setdefault("state", {})
        state["request_id"] = rid
        log_fields = state.setdefault("log", {})
        t0 = time.perf_counter()
        status = {"code": 500}

        async def send_with_id(message: Message) -> None:
            if message["type"] == "http.response.start":
                status["code"] = int(message["status"])
                headers = [h for h in message.get("headers", []) if h[0] != b"x-request-id"]
                message = {**message, "headers": [*headers, (b"x-request-id", rid.encode())]}
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            record: JsonDict = {
                "request_id": rid,
                "method": scope.get("method"),
                "route": scope.get("path"),
                "status": status["code"],
                "ms": round((time.perf_counter() - t0) * 1e3, 2),
            }
            record.update({k: v for k, v in log_fields.items() if k not in record})
            access_log.info("request", extra={"fields": record})
            from service.metrics import METRICS

            METRICS.observe_request(str(scope.get("path")), status["code"], record["ms"] / 1e3)


class JsonFormatter(logging.Formatter):
    """One JSON object per line: time, level, logger, message, and a record's ``fields``."""

    def format(self, record: logging.LogRecord) -> str:
        out: JsonDict = {
            "time": self.formatTime(record, "%Y-%m-%dT%H:%M:%S"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            out.update(fields)
        if record.exc_info:
            out["error"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)
