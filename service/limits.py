"""The upload limit: a pure ASGI middleware that counts request-body bytes as they stream.

FastAPI's own ``max_body_size`` (Starlette's ``RequestBodyLimitMiddleware``, FastAPI
0.168 / Starlette 1.10) answers in plain text and replaces *any* response of a request
whose ``Content-Length`` is too large, even a 503; this one answers with the service's
JSON error shape and decides before routing:

- a ``Content-Length`` above the limit: 413 at once, the body is never read;
- no ``Content-Length`` (chunked transfer) or a body that keeps coming: the bytes are
  counted as the app reads them, and the read that crosses the limit raises
  :class:`BodyTooLarge` (a Starlette ``HTTPException``), so the request ends in a 413
  without the rest of the body being read or buffered.

Either way the 413 carries ``Connection: close``: the server stops reading the body, and
uvicorn drops the connection after answering.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

__all__ = ["BodySizeLimitMiddleware", "BodyTooLarge", "body_limit_detail", "format_bytes"]


def format_bytes(n: int) -> str:
    """``268435456`` -> ``"256 MiB"`` (binary units, at most one decimal)."""
    value = float(n)
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{int(value)} {unit}" if value == int(value) else f"{value:.1f} {unit}"
        value /= 1024
    raise AssertionError("unreachable")  # pragma: no cover


def body_limit_detail(max_bytes: int) -> str:
    """The 413 message: the limit and how to change it."""
    return (
        f"request body larger than the upload limit of {format_bytes(max_bytes)} "
        f"({max_bytes} bytes; server setting BINPOSE_MAX_UPLOAD_BYTES)"
    )


class BodyTooLarge(HTTPException):
    """Raised by the counting ``receive`` when the body crosses the limit."""

    def __init__(self, max_bytes: int) -> None:
        super().__init__(413, body_limit_detail(max_bytes), headers={"Connection": "close"})


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", ()):
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None  # the server's HTTP parser rejects these before us
    return None


class BodySizeLimitMiddleware:
    """Reject request bodies larger than ``max_bytes`` with a JSON 413 (see the module doc).

    Args:
        app: the ASGI app to wrap.
        max_bytes: the largest body in bytes (>= 1).
    """

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        if int(max_bytes) < 1:
            raise ValueError(f"max_bytes must be >= 1, got {max_bytes}")
        self.app = app
        self.max_bytes = int(max_bytes)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = _content_length(scope)
        if declared is not None and declared > self.max_bytes:
            await self._reject(send)
            return
        received = 0

        async def counting_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    raise BodyTooLarge(self.max_bytes)
            return message

        await self.app(scope, counting_receive, send)

    async def _reject(self, send: Send) -> None:
        detail = body_limit_detail(self.max_bytes)
        await send_json_error(send, 413, detail, None, [(b"connection", b"close")])


async def send_json_error(
    send: Send,
    status: int,
    detail: str,
    field: str | None,
    headers: Sequence[tuple[bytes, bytes]] = (),
) -> None:
    """Answer from pure ASGI middleware with the service's error shape
    (``{"detail", "field"}``, as :func:`service.errors.error_response`) and ``headers``."""
    body = json.dumps({"detail": detail, "field": field}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                *headers,
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
