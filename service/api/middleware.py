"""ASGI middleware: refuses oversized or wrongly typed bodies before they are read, and gives
every request an id that its response and its log line carry."""

from __future__ import annotations

import asyncio
import logging
import re
import time
import uuid

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.errors import error_response
from service.api.metrics import UNMATCHED_ROUTE, Metrics
from service.errors import (
    BadContentLength,
    BodyTooLarge,
    RequestTimeout,
    ServiceError,
    UnsupportedMedia,
)

log = logging.getLogger("service.requests")


async def _refuse(scope: Scope, receive: Receive, send: Send, exc: ServiceError) -> None:
    """Answer without handing the body to the app, and close the connection."""
    await error_response(exc, headers={"connection": "close"})(scope, receive, send)


async def _drain(receive: Receive, limit: int) -> None:
    """Read and drop the request body, up to `limit` bytes."""
    seen = 0
    while seen <= limit:
        message = await receive()
        if message["type"] != "http.request":
            return
        seen += len(message.get("body", b""))
        if not message.get("more_body", False):
            return


class BodyLimitMiddleware:
    """413 when Content-Length (or the streamed body) passes `max_body_bytes`; 415 when a
    POST to a multipart route (a path that fully matches one of `multipart_paths`, regular
    expressions) is not multipart/form-data."""

    def __init__(
        self,
        app: ASGIApp,
        max_body_bytes: int,
        multipart_paths: tuple[str, ...],
        body_timeout_s: float = 60.0,
    ) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.multipart_paths = tuple(re.compile(p) for p in multipart_paths)
        self.body_timeout_s = body_timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in ("POST", "PUT", "PATCH"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        length = headers.get("content-length")
        limit = self.max_body_bytes
        if length is not None:
            if not length.isdigit():
                await _refuse(
                    scope, receive, send, BadContentLength("Content-Length is not a number.")
                )
                return
            if int(length) > limit:
                message = f"the body of {int(length)} bytes is over the limit of {limit} bytes."
                await _refuse(scope, receive, send, BodyTooLarge(message))
                return
        if any(p.fullmatch(scope["path"]) for p in self.multipart_paths):
            ctype = headers.get("content-type", "")
            if not ctype.lower().startswith("multipart/form-data"):
                message = (
                    f"send multipart/form-data with parts meta and depth, not {ctype or 'nothing'}."
                )
                # Read and drop the body first (it is within the size limit), so that the
                # client, still sending, reads this answer instead of a reset connection.
                await _drain(receive, limit)
                await _refuse(scope, receive, send, UnsupportedMedia(message))
                return
        received = 0
        response_started = False
        deadline = asyncio.get_running_loop().time() + self.body_timeout_s

        body_done = False

        async def limited_receive() -> Message:
            nonlocal received, body_done
            if body_done:  # e.g. a later wait for http.disconnect: no deadline on that
                return await receive()
            try:
                # a deadline on the running task, not wait_for's new task for every chunk
                async with asyncio.timeout_at(deadline):
                    message = await receive()
            except TimeoutError:
                raise RequestTimeout(
                    f"the body did not arrive within {self.body_timeout_s:g} s."
                ) from None
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                body_done = not message.get("more_body", False)
                if received > limit:
                    raise BodyTooLarge(f"the body is over the limit of {limit} bytes.")
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal response_started
            if message["type"] == "http.response.start":
                response_started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except (BodyTooLarge, RequestTimeout) as exc:
            if not response_started:
                await _refuse(scope, receive, send, exc)


REQUEST_ID_HEADER = "x-request-id"
_ID_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")


def request_id_of(headers: list[tuple[bytes, bytes]]) -> str:
    """The client's X-Request-ID when it is 1-64 plain characters, else a fresh uuid4."""
    for k, v in headers:
        if k.lower() == REQUEST_ID_HEADER.encode():
            given = v.decode("latin-1")
            if 0 < len(given) <= 64 and set(given) <= _ID_CHARS:
                return given
    return uuid.uuid4().hex


class RequestRecordMiddleware:
    """Every response carries an X-Request-ID (the client's, or a new one); one log line per
    request names it with the route, status and milliseconds (an answer maps to one request);
    and the request is counted and timed in `metrics`."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        request_id = request_id_of(scope["headers"])
        scope.setdefault("state", {})["request_id"] = request_id
        started = time.perf_counter()
        status = 0

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
                headers = list(message.get("headers", []))
                headers.append((REQUEST_ID_HEADER.encode(), request_id.encode()))
                message = {**message, "headers": headers}
            await send(message)

        self.metrics.in_flight.inc()
        try:
            await self.app(scope, receive, send_with_id)
        finally:
            self.metrics.in_flight.dec()
            seconds = time.perf_counter() - started
            route = getattr(scope.get("route"), "path", UNMATCHED_ROUTE)
            self.metrics.observe_request(route, scope["method"], status or 500, seconds)
            log.info("%s %s %s %d %.1f ms", request_id, scope["method"], scope["path"], status,
                     seconds * 1000.0)  # fmt: skip
