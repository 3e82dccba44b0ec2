"""Open Inference Protocol v2: the real tritonclient against uvicorn, and the JSON form."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest

from tests.conftest import REPO, sphere_capture
from tests.service.api.test_app import _meta, _mm, _npy
from tests.test_end_to_end import _free_port

MODEL = "tiny-test-bundle"


def _tensors(cap) -> list[dict]:
    i = cap.intrinsics
    depth = _mm(cap)
    return [
        {"name": "depth", "datatype": "UINT16", "shape": list(depth.shape),
         "data": depth.reshape(-1).tolist()},
        {"name": "intrinsics", "datatype": "FP64", "shape": [4], "data": [i.fx, i.fy, i.cx, i.cy]},
        {"name": "T_world_camera", "datatype": "FP64", "shape": [4, 4],
         "data": cap.T_world_camera[0].reshape(-1).tolist()},
        {"name": "T_world_gripper", "datatype": "FP64", "shape": list(cap.T_world_gripper.shape),
         "data": cap.T_world_gripper.reshape(-1).tolist()},
    ]  # fmt: skip


def test_json_tensors_get_the_answer_of_the_multipart_route(client):
    cap = sphere_capture(n_frames=6)
    plain = client.post("/v1/classify", data={"meta": _meta(cap)},
                        files={"depth": ("d.npy", _npy(_mm(cap)))}).json()  # fmt: skip
    r = client.post(f"/v2/models/{MODEL}/infer", json={"id": "q1", "inputs": _tensors(cap)})
    assert r.status_code == 200, r.text
    body = r.json()
    out = {o["name"]: o for o in body["outputs"]}
    assert out["label"]["data"] == [plain["label"]] and body["id"] == "q1"
    expected = [plain["probabilities"][c] for c in body["parameters"]["classes"]]
    assert np.allclose(out["probabilities"]["data"], expected, atol=1e-6)
    assert body["parameters"]["n_points_fused"] == plain["n_points_fused"]


def test_refine_poses_is_a_request_parameter_and_its_outcome_a_response_one(client):
    cap = sphere_capture(n_frames=6)
    meta = json.loads(_meta(cap))
    meta["refine_poses"] = True
    plain = client.post("/v1/classify", data={"meta": json.dumps(meta)},
                        files={"depth": ("d.npy", _npy(_mm(cap)))}).json()  # fmt: skip
    body = client.post(f"/v2/models/{MODEL}/infer", json={
        "inputs": _tensors(cap), "parameters": {"refine_poses": True}}).json()  # fmt: skip
    assert body["parameters"]["pose_refinement_applied"] == plain["pose_refinement"]["applied"]
    unasked = client.post(f"/v2/models/{MODEL}/infer", json={"inputs": _tensors(cap)}).json()
    assert "pose_refinement_applied" not in unasked["parameters"]


def test_protocol_errors_are_error_objects_with_the_stable_code(client):
    cap = sphere_capture(n_frames=4)
    r = client.post(f"/v2/models/{MODEL}/infer", json={"inputs": _tensors(cap)[:2]})
    assert r.status_code == 422 and r.json()["code"] == "invalid_request"
    assert "T_world_camera" in r.json()["error"]
    r = client.post("/v2/models/other/infer", json={"inputs": _tensors(cap)})
    assert r.status_code == 404 and r.json()["code"] == "model_not_found"
    r = client.get(f"/v2/models/{MODEL}/versions/7/ready")
    assert r.status_code == 404 and "version 7" in r.json()["error"]
    bad = _tensors(cap)
    bad[0]["shape"] = [1, 2, 3]
    r = client.post(f"/v2/models/{MODEL}/infer", json={"inputs": bad})
    assert r.status_code == 422 and "needs 6" in r.json()["error"]


@pytest.fixture(scope="module")
def server(tiny_bundle, tmp_path_factory):
    port = _free_port()
    env = dict(os.environ, GARMENT_PORT=str(port), GARMENT_HOST="127.0.0.1",
               GARMENT_BUNDLE_DIR=str(tiny_bundle))  # fmt: skip
    log = (tmp_path_factory.mktemp("oip") / "server.log").open("wb")
    proc = subprocess.Popen([sys.executable, "-m", "service"], cwd=REPO, env=env, stdout=log,
                            stderr=subprocess.STDOUT)  # fmt: skip
    try:
        for _ in range(200):
            try:
                if httpx.get(f"http://127.0.0.1:{port}/v2/health/ready").status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.3)
        yield port
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        log.close()


@pytest.mark.slow
def test_tritonclient_with_binary_tensors_gets_the_answer_of_the_multipart_route(server):
    import tritonclient.http as triton
    from tritonclient.utils import InferenceServerException

    cap = sphere_capture(n_frames=8)
    depth = _mm(cap)
    url = f"http://127.0.0.1:{server}"
    plain = httpx.post(f"{url}/v1/classify", data={"meta": _meta(cap)},
                       files={"depth": ("d.npy", _npy(depth))}, timeout=60).json()  # fmt: skip
    client = triton.InferenceServerClient(url=f"127.0.0.1:{server}")
    assert client.is_server_live() and client.is_model_ready(MODEL)
    meta = client.get_model_metadata(MODEL)
    classes = meta["parameters"]["classes"]
    i = cap.intrinsics
    arrays = {"depth": depth, "intrinsics": np.array([i.fx, i.fy, i.cx, i.cy]),
              "T_world_camera": cap.T_world_camera[0],
              "T_world_gripper": cap.T_world_gripper}  # fmt: skip
    inputs = []
    for name, arr in arrays.items():
        t = triton.InferInput(name, list(arr.shape), "UINT16" if name == "depth" else "FP64")
        t.set_data_from_numpy(arr.astype(np.uint16 if name == "depth" else np.float64),
                              binary_data=name != "intrinsics")  # fmt: skip
        inputs.append(t)
    outputs = [triton.InferRequestedOutput("probabilities", binary_data=True),
               triton.InferRequestedOutput("label", binary_data=True)]  # fmt: skip
    result = client.infer(MODEL, inputs, outputs=outputs)
    assert result.as_numpy("label")[0].decode() == plain["label"]
    expected = np.array([plain["probabilities"][c] for c in classes], np.float32)
    assert np.allclose(result.as_numpy("probabilities"), expected, atol=1e-6)
    with pytest.raises(InferenceServerException, match="no model"):
        client.infer("nope", inputs)
