"""Error answers: every failure becomes one JSON :class:`~service.schemas.ErrorResponse`.

- :class:`ServiceError` carries the status, the message and the field at fault; the
  routes and the upload decoding raise it.
- FastAPI's request validation errors (a bad ``?refine=``) become 422 with a one-line
  ``detail`` naming the parameter, plus FastAPI's list under ``errors``.
- Starlette's HTTP errors (404, 405, the 413 of the body limit, the 400 of a malformed
  multipart body) keep their status with a clear ``detail``.
- A client that disconnects mid-upload is logged (info) and gets a 400 nobody reads.
- Anything else is a bug: it is logged with its traceback and answered as a JSON 500
  without one (the last line of defence; the tests show every bad input gets its 4xx).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from binpose.jsontypes import JsonDict
from service.limits import body_limit_detail

__all__ = ["ServiceError", "error_response", "install_error_handlers"]

log = logging.getLogger("service")


class ServiceError(Exception):
    """An answer other than 200, raised anywhere in request handling.

    Args:
        status_code: the HTTP status (415, 422, 503, ...).
        detail: the message for the client; names the field and the problem.
        field: the form field or query parameter at fault, if any.
        headers: extra response headers (e.g. ``Retry-After``).
    """

    def __init__(
        self,
        status_code: int,
        detail: str,
        field: str | None = None,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(detail)
        self.status_code = int(status_code)
        self.detail = detail
        self.field = field
        self.headers = dict(headers or {})


def error_response(
    status_code: int,
    detail: str,
    field: str | None = None,
    headers: dict[str, str] | None = None,
    errors: list[JsonDict] | None = None,
) -> JSONResponse:
    body: JsonDict = {"detail": detail, "field": field}
    if errors is not None:
        body["errors"] = errors
    return JSONResponse(body, status_code=status_code, headers=headers)


def _jsonable_errors(errors: Iterable[JsonDict]) -> list[JsonDict]:
    out = []
    for e in errors:
        out.append(
            {
                "type": str(e.get("type", "")),
                "loc": [str(p) for p in e.get("loc", ())],
                "msg": str(e.get("msg", "")),
            }
        )
    return out


def _validation_detail(errors: list[JsonDict]) -> tuple[str, str | None]:
    if not errors:
        return "invalid request", None
    first = errors[0]
    loc = [p for p in first["loc"] if p not in ("body",)]
    where = loc[0] if loc else "request"
    name = loc[-1] if len(loc) > 1 else None
    label = f"{where} parameter {name!r}" if name else where
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return f"{label}: {first['msg']}{more}", name


def install_error_handlers(app: FastAPI, max_upload_bytes: int) -> None:
    """Register the handlers described in the module docstring on ``app``."""

    @app.exception_handler(ServiceError)
    async def _service_error(request: Request, exc: ServiceError) -> JSONResponse:
        return error_response(exc.status_code, exc.detail, exc.field, exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = _jsonable_errors(exc.errors())
        detail, field = _validation_detail(errors)
        return error_response(422, detail, field, errors=errors)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = str(exc.detail)
        if exc.status_code == 413:
            detail = body_limit_detail(max_upload_bytes)
        elif exc.status_code == 400 and request.url.path == "/predict":
            detail = f"malformed multipart body: {detail}"
        return error_response(exc.status_code, detail, headers=getattr(exc, "headers", None))

    @app.exception_handler(ClientDisconnect)
    async def _disconnect(request: Request, exc: ClientDisconnect) -> JSONResponse:
        # the client left mid-upload: nothing to answer (uvicorn drops this response)
        log.info("client disconnected during %s %s", request.method, request.url.path)
        return error_response(400, "the client disconnected before the body was complete")

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        rid = (request.scope.get("state") or {}).get("request_id")
        log.error(
            "unexpected error on %s %s (request %s)",
            request.method,
            request.url.path,
            rid,
            exc_info=exc,
        )
        # ServerErrorMiddleware answers outside the request-id middleware: add it here
        headers = {"X-Request-ID": str(rid)} if rid else None
        return error_response(
            500, f"internal error ({type(exc).__name__}); see the server log", headers=headers
        )
