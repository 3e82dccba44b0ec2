"""The whole-body reader of the binary route: the bytes sent, whether their length is declared."""

from __future__ import annotations

import os

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import Response
from starlette.routing import Route
from starlette.testclient import TestClient

from service.api.body import read_body


async def _echo(request: Request) -> Response:
    body = await read_body(request)
    return Response(bytes(body), headers={"x-type": type(body).__name__})


def _client() -> TestClient:
    return TestClient(Starlette(routes=[Route("/echo", _echo, methods=["POST"])]))


def test_a_declared_body_comes_back_whole_in_one_buffer():
    data = os.urandom(3_000_017)
    with _client() as client:
        r = client.post("/echo", content=data)
    assert r.content == data and r.headers["x-type"] == "bytearray"


def test_a_chunked_body_without_a_length_grows_the_buffer():
    chunks = [os.urandom(n) for n in (1, 70_000, 0, 5, 200_000)]
    with _client() as client:
        r = client.post("/echo", content=iter(chunks))
    assert r.content == b"".join(chunks)
    with _client() as client:
        assert client.post("/echo", content=b"").content == b""
