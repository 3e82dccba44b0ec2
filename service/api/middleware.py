"""ASGI middleware that refuses oversized or wrongly typed bodies before they are read."""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


class BodyTooLarge(Exception):
    """The streamed body passed the cap."""


async def _send_error(send: Send, status: int, code: str, message: str) -> None:
    body = json.dumps({"code": code, "message": message}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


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
                await _send_error(
                    send, 400, "bad_content_length", "Content-Length is not a number."
                )
                return
            if int(length) > limit:
                await _send_error(
                    send,
                    413,
                    "body_too_large",
                    f"the body of {int(length)} bytes is over the limit of {limit} bytes.",
                )
                return
        if scope["path"] in self.multipart_paths:
            ctype = headers.get("content-type", "")
            if not ctype.lower().startswith("multipart/form-data"):
                await _send_error(
                    send,
                    415,
                    "unsupported_media_type",
                    f"send multipart/form-data with parts meta and depth, "
                    f"not {ctype or 'nothing'}.",
                )
                return
        received = 0
        response_started = False

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLarge
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal response_started
            if message["type"] == "http.response.start":
                response_started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge:
            if not response_started:
                await _send_error(
                    send, 413, "body_too_large", f"the body is over the limit of {limit} bytes."
                )
