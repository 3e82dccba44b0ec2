"""HTTP status of every `service.errors` type, and the handlers that answer with ErrorResponse."""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.api.decode import validation_message
from service.api.schemas import ErrorResponse
from service.errors import (
    BadContentLength,
    BodyTooLarge,
    BundleError,
    ClientError,
    InternalError,
    InvalidRequest,
    MalformedBody,
    MethodNotAllowed,
    ModelNotFound,
    NotReady,
    Overloaded,
    RequestTimeout,
    RouteNotFound,
    ServerError,
    ServiceError,
    SessionBusy,
    SessionFull,
    SessionNotFound,
    TooManySessions,
    UnsupportedMedia,
)

log = logging.getLogger("service")

# Looked up along the exception's MRO, so a subclass inherits its family's status.
STATUS: dict[type[ServiceError], int] = {
    ClientError: 422,
    BodyTooLarge: 413,
    RequestTimeout: 408,
    UnsupportedMedia: 415,
    BadContentLength: 400,
    MalformedBody: 400,
    RouteNotFound: 404,
    ModelNotFound: 404,
    MethodNotAllowed: 405,
    SessionNotFound: 404,
    SessionFull: 413,
    SessionBusy: 409,
    ServerError: 500,
    BundleError: 500,
    InternalError: 500,
    NotReady: 503,
    Overloaded: 503,
    TooManySessions: 503,
}

RESPONSES: dict[int | str, dict[str, Any]] = {
    400: {"model": ErrorResponse, "description": "Malformed body or Content-Length."},
    408: {"model": ErrorResponse, "description": "The body did not arrive in time."},
    413: {"model": ErrorResponse, "description": "Body over the size cap."},
    415: {
        "model": ErrorResponse,
        "description": "Not multipart, or a depth part of no known format.",
    },
    422: {"model": ErrorResponse, "description": "Invalid content."},
    503: {"model": ErrorResponse, "description": "Not ready, or overloaded."},
}
MODEL_NOT_FOUND: dict[int | str, dict[str, Any]] = {
    404: {"description": 'No such model or version: {"error", "code"}.'}
}


def status_of(error: type[ServiceError]) -> int:
    """The HTTP status that answers an error type."""
    for cls in error.__mro__:
        if cls in STATUS:
            return STATUS[cls]
    raise KeyError(f"{error.__name__} has no HTTP status")


# Seconds a client should wait before it retries a 503.
RETRY_AFTER_S: dict[type[ServiceError], int] = {Overloaded: 1, NotReady: 5, TooManySessions: 5}


def error_response(exc: ServiceError, headers: dict[str, str] | None = None) -> JSONResponse:
    """The JSON answer to an error: {"code", "message"} with the status of its type; a 503
    says when to retry (Retry-After)."""
    body = ErrorResponse(code=exc.code, message=exc.message)
    retry = RETRY_AFTER_S.get(type(exc))
    if retry is not None:
        headers = {**(headers or {}), "retry-after": str(retry)}
    return JSONResponse(status_code=status_of(type(exc)), content=body.model_dump(),
                        headers=headers)  # fmt: skip


def _http_error(exc: StarletteHTTPException) -> ServiceError:
    """Starlette's own refusals, as the service's error types."""
    if isinstance(exc.__cause__, BodyTooLarge | RequestTimeout):
        return exc.__cause__
    if exc.status_code == 404:
        return RouteNotFound(f"no route here: {exc.detail}.")
    if exc.status_code == 405:
        return MethodNotAllowed(f"this route does not take that method: {exc.detail}.")
    if exc.status_code < 500:
        return MalformedBody(f"the body could not be parsed: {exc.detail}")
    return InternalError(f"the service failed: {exc.detail}")


INFERENCE_PROTOCOL_PREFIX = "/v2/models"


def _answer(request: Request, exc: ServiceError) -> JSONResponse:
    """An ErrorResponse, or on the inference protocol's routes its {"error": ...} form (with
    the stable code beside it)."""
    if not request.url.path.startswith(INFERENCE_PROTOCOL_PREFIX):
        return error_response(exc)
    plain = error_response(exc)
    retry = {k: v for k, v in plain.headers.items() if k == "retry-after"}
    return JSONResponse(status_code=plain.status_code, headers=retry,
                        content={"error": exc.message, "code": exc.code})  # fmt: skip


def install_error_handlers(app: FastAPI) -> None:
    """Answer every exception with an ErrorResponse; log what is a server fault."""

    @app.exception_handler(ServiceError)
    async def service_error(request: Request, exc: ServiceError) -> JSONResponse:
        if isinstance(exc, BundleError | InternalError):
            log.error("server fault: %s", exc.message)
        return _answer(request, exc)

    @app.exception_handler(RequestValidationError)
    async def request_invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        return _answer(request, InvalidRequest(validation_message(list(exc.errors()))))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return _answer(request, _http_error(exc))

    @app.exception_handler(Exception)
    async def internal(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error")
        fault = InternalError("the service failed unexpectedly; this is a bug.")
        return _answer(request, fault)
