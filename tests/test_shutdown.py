"""SIGTERM during a request: the request is answered, new connections are refused, exit 0."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import httpx
import pytest

from service.client import GarmentClient
from tests.conftest import REPO, SAMPLE_CAPTURE
from tests.test_end_to_end import _free_port


def _multipart(boundary: str) -> bytes:
    meta = (SAMPLE_CAPTURE / "meta.json").read_bytes()
    depth = (SAMPLE_CAPTURE / "depth.npz").read_bytes()
    b = boundary.encode()
    return (b"--" + b + b'\r\nContent-Disposition: form-data; name="meta"\r\n\r\n' + meta
            + b"\r\n--" + b + b'\r\nContent-Disposition: form-data; name="depth"; '
            b'filename="depth.npz"\r\nContent-Type: application/octet-stream\r\n\r\n' + depth
            + b"\r\n--" + b + b"--\r\n")  # fmt: skip


@pytest.mark.slow
def test_sigterm_lets_the_request_in_flight_finish_refuses_new_ones_and_exits_0(
    tiny_bundle, tmp_path
):
    port = _free_port()
    env = dict(os.environ, GARMENT_PORT=str(port), GARMENT_HOST="127.0.0.1",
               GARMENT_BUNDLE_DIR=str(tiny_bundle))  # fmt: skip
    log = (tmp_path / "server.log").open("wb")
    proc = subprocess.Popen([sys.executable, "-m", "service"], cwd=REPO, env=env, stdout=log,
                            stderr=subprocess.STDOUT)  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        with GarmentClient(url) as client:
            assert client.wait_until_ready(60)
        body = _multipart("b0undary")
        started = threading.Event()
        answer: dict[str, httpx.Response] = {}

        def slow_body():
            step = len(body) // 6 + 1
            for i in range(0, len(body), step):
                yield body[i : i + step]
                started.set()
                time.sleep(0.4)

        def post() -> None:
            answer["r"] = httpx.post(
                f"{url}/v1/classify", content=slow_body(), timeout=60,
                headers={"content-type": "multipart/form-data; boundary=b0undary"},
            )  # fmt: skip

        worker = threading.Thread(target=post)
        worker.start()
        assert started.wait(20)
        proc.send_signal(signal.SIGTERM)
        time.sleep(0.5)
        with pytest.raises(httpx.TransportError):
            httpx.get(f"{url}/v2/health/live", timeout=2)
        worker.join(60)
        assert answer["r"].status_code == 200, answer["r"].text
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        log.close()
