"""Error responses: every failure is JSON ``{"error", "detail"}``, bad input is never a 500.

Domain errors map to statuses here, at the API edge only: invalid input 422, not found
404, conflict 409, permission 403, database or job engine unavailable 503.
"""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from mpctune.api.schemas import ErrorBody, FieldError
from mpctune.errors import (
    ConflictError,
    InvalidInputError,
    MpctuneError,
    NotFoundError,
    PermissionDeniedError,
)

_log = logging.getLogger(__name__)

_STATUS_CODES = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    409: "conflict",
    413: "payload_too_large",
    415: "unsupported_media_type",
    422: "invalid_input",
    429: "quota_exceeded",
    503: "unavailable",
}


class ApiError(Exception):
    """An error raised by a route: HTTP status, short code and readable message."""

    def __init__(
        self, status: int, detail: str, *, code: str | None = None, headers: Any = None
    ) -> None:
        super().__init__(detail)
        self.status = status
        self.code = code or _STATUS_CODES.get(status, "error")
        self.detail = detail
        self.headers = headers


def error_response(
    status: int,
    detail: str,
    *,
    code: str | None = None,
    fields: list[FieldError] | None = None,
    headers: dict[str, str] | None = None,
) -> JSONResponse:
    """The JSON error body with ``status``."""
    body = ErrorBody(error=code or _STATUS_CODES.get(status, "error"), detail=detail, fields=fields)
    return JSONResponse(body.model_dump(exclude_none=True), status_code=status, headers=headers)


def _domain_status(exc: MpctuneError) -> int:
    from mpctune.jobs.admission import QuotaExceededError

    for kind, status in (
        (QuotaExceededError, 429),
        (NotFoundError, 404),
        (ConflictError, 409),
        (PermissionDeniedError, 403),
        (InvalidInputError, 422),
    ):
        if isinstance(exc, kind):
            return status
    return 503 if isinstance(exc, RuntimeError) else 400


def _field_name(loc: tuple[Any, ...]) -> str:
    parts = [str(p) for p in loc if p not in ("body",)]
    return ".".join(parts) or "body"


def _field_error(error: Any) -> FieldError:
    if error.get("type") == "json_invalid":  # loc is ("body", <character offset>)
        offset = error["loc"][-1] if error.get("loc") else "?"
        return FieldError(field="body", message=f"not valid JSON (at character {offset})")
    return FieldError(field=_field_name(tuple(error["loc"])), message=error["msg"])


async def _on_validation(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    fields = [_field_error(e) for e in exc.errors()]
    detail = "; ".join(f"{f.field}: {f.message}" for f in fields) or "invalid request"
    return error_response(422, detail, fields=fields)


async def _on_api_error(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, ApiError)
    return error_response(exc.status, exc.detail, code=exc.code, headers=exc.headers)


# What FastAPI raises (as a 400) for a body it cannot decode, e.g. invalid UTF-8.
_UNPARSABLE_BODY = "There was an error parsing the body"


async def _on_http(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    if exc.status_code == 400 and exc.detail == _UNPARSABLE_BODY:
        # The documented answer to a malformed body, like invalid JSON: 422 naming it.
        message = "not valid JSON in UTF-8"
        return error_response(
            422, f"body: {message}", fields=[FieldError(field="body", message=message)]
        )
    headers = dict(exc.headers) if exc.headers else None
    return error_response(exc.status_code, str(exc.detail), headers=headers)


async def _on_domain(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, MpctuneError)
    status = _domain_status(exc)
    if status >= 500:
        _log.warning("service unavailable: %s", exc)
    detail = str(exc)
    if isinstance(exc, InvalidInputError):
        field = detail.split(":", 1)[0] if ":" in detail else "body"
        return error_response(422, detail, fields=[FieldError(field=field, message=detail)])
    return error_response(status, detail)


async def _on_unexpected(_: Request, exc: Exception) -> JSONResponse:
    _log.exception("unhandled error", exc_info=exc)
    return error_response(500, "internal error (logged on the server)", code="internal")


def install_error_handlers(app: FastAPI) -> None:
    """Register the handlers that turn every failure into the JSON error body."""
    app.add_exception_handler(Exception, _on_unexpected)
    app.add_exception_handler(RequestValidationError, _on_validation)
    app.add_exception_handler(ApiError, _on_api_error)
    app.add_exception_handler(StarletteHTTPException, _on_http)
    app.add_exception_handler(MpctuneError, _on_domain)


class BodySizeLimit:
    """ASGI middleware answering 413 to request bodies over ``max_bytes``.

    Declared sizes (Content-Length) are refused before reading; chunked bodies are counted
    as they arrive.
    """

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.max_bytes):
            await self._refuse(scope, receive, send)
            return
        received = 0
        refused = False

        async def counted() -> Message:
            # A chunked body is refused as soon as it passes the limit: the 413 is sent
            # here, and the app sees the client gone (whatever it answers is dropped).
            nonlocal received, refused
            message = await receive()
            if message["type"] == "http.request" and not refused:
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    refused = True
                    await self._refuse(scope, receive, send)
                    return {"type": "http.disconnect"}
            return message

        async def guarded(message: Message) -> None:
            if not refused:
                await send(message)

        await self.app(scope, counted, guarded)

    async def _refuse(self, scope: Scope, receive: Receive, send: Send) -> None:
        response = error_response(413, f"request body over {self.max_bytes} bytes")
        await response(scope, receive, send)
