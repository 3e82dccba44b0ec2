"""Multipart file parts are written into their spool as they arrive, without a thread hop each."""

from __future__ import annotations

import asyncio
import json

import httpx
import numpy as np
import pytest
import starlette.datastructures
from fastapi import FastAPI, UploadFile
from starlette.datastructures import UploadFile as StarletteUpload

from service.api.app import create_app
from service.api.uploads import write_uploads_in_place
from service.settings import Settings


@pytest.fixture
def hops(monkeypatch):
    """How many calls Starlette's UploadFile hands to a worker thread."""
    calls: list[str] = []
    original = starlette.datastructures.run_in_threadpool

    async def counted(func, *args, **kwargs):
        calls.append(getattr(func, "__name__", "?"))
        return await original(func, *args, **kwargs)

    monkeypatch.setattr(starlette.datastructures, "run_in_threadpool", counted)
    yield calls
    write_uploads_in_place(True)  # the service's default, for the tests after this one


def _echo_app() -> FastAPI:
    app = FastAPI()

    @app.post("/upload")
    def upload(depth: UploadFile) -> dict:
        data = depth.file.read()
        return {"size": len(data), "sum": int(np.frombuffer(data, np.uint8).sum(dtype=np.int64))}

    return app


def _post_in_chunks(app: FastAPI, body: bytes, chunk: int = 65536) -> tuple[int, dict]:
    """POST a multipart body to the app as a server delivers it: in chunks of `chunk` bytes."""
    part = ("d.npy", body, "application/octet-stream")
    request = httpx.Request("POST", "http://test/upload", files={"depth": part})
    raw = request.read()
    headers = [(k.lower().encode(), v.encode()) for k, v in request.headers.items()]
    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
             "scheme": "http", "path": "/upload", "raw_path": b"/upload", "query_string": b"",
             "root_path": "", "headers": headers, "server": ("test", 80),
             "client": ("test", 1)}  # fmt: skip
    pieces = [raw[i : i + chunk] for i in range(0, len(raw), chunk)]
    sent: list[dict] = []

    async def receive() -> dict:
        data = pieces.pop(0)
        return {"type": "http.request", "body": data, "more_body": bool(pieces)}

    async def send(message: dict) -> None:
        sent.append(message)

    async def run() -> None:
        await app(scope, receive, send)

    asyncio.run(run())
    status = next(m["status"] for m in sent if m["type"] == "http.response.start")
    answer = b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body")
    return status, json.loads(answer)


@pytest.mark.parametrize("in_place", [True, False])
def test_a_large_part_arrives_whole_with_or_without_thread_hops(hops, in_place):
    body = np.random.default_rng(0).integers(0, 256, 6_000_000, dtype=np.uint8).tobytes()
    write_uploads_in_place(in_place)
    status, answer = _post_in_chunks(_echo_app(), body)
    assert status == 200
    assert answer == {"size": len(body), "sum": int(np.frombuffer(body, np.uint8).sum())}
    writes = hops.count("write")
    if in_place:
        # Written on the loop; only the spool's seek and close may still go to a thread.
        assert writes == 0 and len(hops) <= 2
    else:
        assert writes > 60  # Starlette's own: every chunk past the first megabyte


def test_the_setting_chooses_the_writes(tiny_bundle):
    from service.api.uploads import _STARLETTES_WRITE, _write_in_place

    create_app(Settings(bundle_dir=tiny_bundle, upload_writes_in_place=False))
    assert StarletteUpload.write is _STARLETTES_WRITE
    create_app(Settings(bundle_dir=tiny_bundle))
    assert StarletteUpload.write is _write_in_place
