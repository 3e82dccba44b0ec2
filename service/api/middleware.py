"""ASGI middleware that refuses oversized or wrongly typed bodies before they are read."""

from __future__ import annotations

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.errors import error_response
from service.errors import BadContentLength, BodyTooLarge, ServiceError, UnsupportedMedia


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
    POST to a multipart route is not multipart/form-data."""

    def __init__(self, app: ASGIApp, max_body_bytes: int, multipart_paths: tuple[str, ...]) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.multipart_paths = multipart_paths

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
        if scope["path"] in self.multipart_paths:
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

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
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
        except BodyTooLarge as exc:
            if not response_started:
                await _refuse(scope, receive, send, exc)
