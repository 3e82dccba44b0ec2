"""The committed bundle served by a real uvicorn process, posted to through httpx."""

import json
import os
import socket
import subprocess
import sys

import httpx
import pytest

from service.bundle import load_bundle
from service.client import GarmentClient
from service.pipeline.flow import classify_cloud, fuse_capture
from tests.conftest import DEFAULT_BUNDLE, REPO, SAMPLE_CAPTURE


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    port = _free_port()
    log_path = tmp_path_factory.mktemp("server") / "server.log"
    env = dict(
        os.environ,
        GARMENT_PORT=str(port),
        GARMENT_HOST="127.0.0.1",
        GARMENT_BUNDLE_DIR=str(DEFAULT_BUNDLE),
    )
    log = log_path.open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "service"], cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT
    )
    url = f"http://127.0.0.1:{port}"
    try:
        with GarmentClient(url) as client:
            ready = client.wait_until_ready(60)
        if not ready:
            raise RuntimeError("the service did not become ready in 60 s: " + log_path.read_text())
        yield url
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        log.close()


def _post_sample(url: str) -> httpx.Response:
    meta = (SAMPLE_CAPTURE / "meta.json").read_text()
    with (SAMPLE_CAPTURE / "depth.npz").open("rb") as f:
        return httpx.post(
            f"{url}/v1/classify",
            data={"meta": meta},
            files={"depth": ("depth.npz", f, "application/octet-stream")},
            timeout=60,
        )


@pytest.mark.slow
def test_the_served_sample_capture_is_classified_with_probabilities(server):
    r = _post_sample(server)
    assert r.status_code == 200, r.text
    body = r.json()
    manifest = json.loads((DEFAULT_BUNDLE / "bundle.json").read_text())
    assert body["bundle_id"] == manifest["bundle_id"]
    assert set(body["probabilities"]) == {"pants", "shorts", "shirt", "tshirt", "towel"}
    assert sum(body["probabilities"].values()) == pytest.approx(1.0, abs=1e-6)
    assert body["n_points_fused"] > 2000
    # The same request gives the same answer: sampling is seeded and fusion order canonical.
    again = _post_sample(server).json()
    assert again["probabilities"] == body["probabilities"]


@pytest.mark.slow
def test_a_bad_request_does_not_take_the_server_down(server):
    r = httpx.post(
        f"{server}/v1/classify",
        data={"meta": "{}"},
        files={"depth": ("d.npy", b"\x93NUMPYbroken")},
        timeout=30,
    )
    assert r.status_code == 422
    assert httpx.get(f"{server}/v2/health/live", timeout=5).status_code == 200
    assert _post_sample(server).status_code == 200


@pytest.mark.slow
def test_the_offline_path_gives_the_served_answer_bit_for_bit(server):
    """Training's path (the capture folder read back, fused and classified in-process) and the
    served path (multipart through uvicorn) give the same cloud size and the same probabilities
    to the last bit (JSON carries a float64 exactly)."""
    from model_export.sensor.upload import read_wire

    bundle = load_bundle(DEFAULT_BUNDLE, threads=1)
    prep = bundle.preprocessing
    points = fuse_capture(read_wire(SAMPLE_CAPTURE), prep)
    offline = classify_cloud(points, bundle.encoder, bundle.classifier, prep)
    served = _post_sample(server).json()
    assert served["n_points_fused"] == offline.n_points
    assert served["label"] == offline.label
    assert served["probabilities"] == offline.probabilities


@pytest.mark.slow
def test_a_session_driven_over_http_settles_and_its_full_turn_is_the_one_shot_answer(server):
    """A session through uvicorn: frames 5 at a time until every frame is in; the last answer
    is the one-shot answer, and `settled` follows the default bundle's stopping rule."""
    from service.pipeline.session import StoppingRule

    rule = StoppingRule.from_manifest(json.loads((DEFAULT_BUNDLE / "bundle.json").read_text()))
    with GarmentClient(server) as client:
        steps = client.stream_path(SAMPLE_CAPTURE, batch=5, until_settled=False)
        for s in steps:
            if s["label"] is not None:
                top = max(s["probabilities"].values())
                assert s["settled"] == rule.settled(s["turn_deg"], top)
        assert steps[-1]["probabilities"] == _post_sample(server).json()["probabilities"]
        gone = httpx.get(f"{server}/v1/sessions/{steps[-1]['session_id']}", timeout=5)
        assert gone.status_code == 404
