import io
import json
import shutil
import threading
import time
import zipfile

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from service.api.app import create_app
from service.api.dependencies import ModelState
from service.settings import Settings
from tests.conftest import sphere_capture

CLASSES = ["pants", "shorts", "shirt", "tshirt", "towel"]


def _meta(cap, unit="mm", **extra):
    i = cap.intrinsics
    meta = {
        "intrinsics": {
            "fx": i.fx,
            "fy": i.fy,
            "cx": i.cx,
            "cy": i.cy,
            "width": i.width,
            "height": i.height,
        },
        "depth_unit": unit,
        "T_world_camera": cap.T_world_camera[0].tolist(),
        "T_world_gripper": cap.T_world_gripper.tolist(),
    }
    meta.update(extra)
    return json.dumps(meta)


def _npy(arr):
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def _png(frame_mm):
    buf = io.BytesIO()
    Image.fromarray(frame_mm).save(buf, format="PNG")
    return buf.getvalue()


@pytest.fixture(scope="module")
def capture():
    return sphere_capture(n_frames=12)


def _mm(cap):
    return np.round(cap.depth_m * 1000).astype(np.uint16)


def test_classify_returns_probabilities_over_the_five_classes(client, capture):
    r = client.post(
        "/v1/classify",
        data={"meta": _meta(capture)},
        files={"depth": ("d.npy", _npy(_mm(capture)))},
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert sorted(body["probabilities"]) == sorted(CLASSES)
    assert sum(body["probabilities"].values()) == pytest.approx(1.0, abs=1e-6)
    assert body["label"] == max(body["probabilities"], key=body["probabilities"].get)
    assert body["bundle_id"] == "tiny-test-bundle"
    assert body["n_points_fused"] > 1000
    assert {"segment", "fuse", "encode", "total"} <= set(body["timings_ms"])


def test_the_same_capture_as_npz_metres_and_as_pngs_gives_the_same_answer(client, capture):
    mm = _mm(capture)
    a = client.post(
        "/v1/classify", data={"meta": _meta(capture)}, files={"depth": ("d.npy", _npy(mm))}
    ).json()
    buf = io.BytesIO()
    np.savez_compressed(buf, depth=mm.astype(np.float32) / 1000)
    b = client.post(
        "/v1/classify",
        data={"meta": _meta(capture, unit="m")},
        files={"depth": ("d.npz", buf.getvalue())},
    ).json()
    files = [("depth", (f"{i:03d}.png", _png(f))) for i, f in enumerate(mm)]
    c = client.post("/v1/classify", data={"meta": _meta(capture)}, files=files).json()
    # PNG frames carry the very same millimetres; metres differ from mm * 0.001 in the last bit.
    assert c["probabilities"] == a["probabilities"]
    assert abs(b["n_points_fused"] - a["n_points_fused"]) <= 0.01 * a["n_points_fused"]
    for k in CLASSES:
        assert b["probabilities"][k] == pytest.approx(a["probabilities"][k], abs=2e-3)


def test_oversized_body_is_refused_before_it_is_read(client):
    r = client.post(
        "/v1/classify",
        content=b"x" * 16,
        headers={"content-type": "multipart/form-data; boundary=x", "content-length": "9000000"},
    )
    assert r.status_code == 413 and r.json()["code"] == "body_too_large"


def test_streamed_body_over_the_cap_is_refused(client):
    def chunks():
        for _ in range(10):
            yield b"y" * 1_000_000

    r = client.post(
        "/v1/classify",
        content=chunks(),
        headers={"content-type": "multipart/form-data; boundary=x"},
    )
    assert r.status_code == 413


def test_json_body_is_an_unsupported_media_type(client):
    r = client.post("/v1/classify", json={"meta": {}})
    assert r.status_code == 415 and r.json()["code"] == "unsupported_media_type"


def test_a_depth_part_of_unknown_format_is_415(client, capture):
    r = client.post(
        "/v1/classify",
        data={"meta": _meta(capture)},
        files={"depth": ("d.jpg", b"\xff\xd8\xff\xe0garbage")},
    )
    assert r.status_code == 415


@pytest.mark.parametrize(
    ("mutate", "code", "needle"),
    [
        (
            lambda m: m.update(T_world_gripper=m["T_world_gripper"][:-1]),
            "invalid_capture",
            "T_world_gripper holds 11",
        ),
        (
            lambda m: m["T_world_gripper"][3][0].__setitem__(0, 5.0),
            "invalid_capture",
            "not a rigid transform",
        ),
        (lambda m: m.update(depth_unit="m"), "invalid_capture", "float32"),
        (lambda m: m["intrinsics"].update(width=100), "invalid_capture", "intrinsics say"),
        (lambda m: m.pop("intrinsics"), "invalid_meta", "intrinsics"),
        (lambda m: m.update(region={"radius_m": 0.2, "bottom_m": 0.1}), "empty_region", "region"),
    ],
)
def test_invalid_content_is_422_with_a_stable_code(client, capture, mutate, code, needle):
    meta = json.loads(_meta(capture))
    mutate(meta)
    r = client.post(
        "/v1/classify",
        data={"meta": json.dumps(meta)},
        files={"depth": ("d.npy", _npy(_mm(capture)))},
    )
    assert r.status_code == 422, r.text
    assert r.json()["code"] == code and needle in r.json()["message"]


def test_missing_parts_and_bad_json_are_422(client, capture):
    r = client.post(
        "/v1/classify", data={"meta": "{not json"}, files={"depth": ("d.npy", _npy(_mm(capture)))}
    )
    assert r.status_code == 422 and r.json()["code"] == "invalid_meta"
    r = client.post("/v1/classify", data={"meta": _meta(capture)}, files={"other": ("d.npy", b"1")})
    assert r.status_code == 422 and r.json()["code"] == "invalid_request"


def test_a_truncated_npy_is_422_and_the_server_keeps_serving(client, capture):
    data = _npy(_mm(capture))
    r = client.post(
        "/v1/classify",
        data={"meta": _meta(capture)},
        files={"depth": ("d.npy", data[: len(data) // 2])},
    )
    assert r.status_code == 422
    assert client.get("/v2/health/ready").status_code == 200


def test_health_and_model_routes(client, tiny_bundle):
    assert client.get("/v2/health/live").json()["status"] == "live"
    assert client.get("/v2/health/ready").json()["status"] == "ready"
    manifest = client.get("/v1/model").json()
    assert manifest == json.loads((tiny_bundle / "bundle.json").read_text())


def test_a_tampered_bundle_never_becomes_ready_and_names_the_file(tiny_bundle, tmp_path, capture):
    bad = tmp_path / "bad"
    shutil.copytree(tiny_bundle, bad)
    with (bad / "classifier.joblib").open("ab") as f:
        f.write(b"tampered")
    with TestClient(create_app(Settings(bundle_dir=bad))) as c:
        assert c.get("/v2/health/live").status_code == 200
        r = c.get("/v2/health/ready")
        assert r.status_code == 503 and "classifier.joblib" in r.json()["message"]
        r = c.post(
            "/v1/classify",
            data={"meta": _meta(capture)},
            files={"depth": ("d.npy", _npy(_mm(capture)))},
        )
        assert r.status_code == 503 and r.json()["code"] == "not_ready"
        assert r.headers["retry-after"] == "5"


def test_a_bundle_for_another_pipeline_version_is_refused(tiny_bundle, tmp_path):
    from service.bundle import sha256_file

    bad = tmp_path / "v0"
    shutil.copytree(tiny_bundle, bad)
    manifest = json.loads((bad / "bundle.json").read_text())
    manifest["preprocessing"]["pipeline_version"] = 0
    (bad / "bundle.json").write_text(json.dumps(manifest))
    assert sha256_file(bad / "encoder.onnx") == manifest["files"]["encoder.onnx"]
    with TestClient(create_app(Settings(bundle_dir=bad))) as c:
        r = c.get("/v2/health/ready")
        assert r.status_code == 503 and "pipeline version" in r.json()["message"]


def test_unknown_route_is_a_json_404(client):
    r = client.get("/nope")
    assert r.status_code == 404 and r.json()["code"] == "not_found"


def _sphere_points(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    return (0.15 * v / np.linalg.norm(v, axis=1, keepdims=True) + [0.1, 0, -0.4]).astype(np.float32)


def test_classify_points_takes_npy_and_ply_and_agrees(client, tmp_path):
    import open3d as o3d

    pts = _sphere_points()
    a = client.post("/v1/classify/points", files={"points": ("c.npy", _npy(pts))})
    assert a.status_code == 200, a.text
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
    o3d.io.write_point_cloud(str(tmp_path / "c.ply"), cloud, write_ascii=False)
    b = client.post(
        "/v1/classify/points", files={"points": ("c.ply", (tmp_path / "c.ply").read_bytes())}
    )
    assert b.status_code == 200, b.text
    assert a.json()["n_points_fused"] == b.json()["n_points_fused"] == 3000
    for k in CLASSES:
        assert b.json()["probabilities"][k] == pytest.approx(a.json()["probabilities"][k], abs=1e-5)


@pytest.mark.parametrize(
    ("payload", "status", "code"),
    [
        (np.zeros((10, 3), np.float32), 422, "empty_point_cloud"),
        (np.zeros((100, 2), np.float32), 422, "invalid_point_cloud"),
        (np.zeros((100, 3), np.int32), 422, "invalid_point_cloud"),
        (b"GIF89a-not-a-cloud", 415, "unsupported_media_type"),
    ],
)
def test_bad_point_clouds_are_refused_with_a_code(client, payload, status, code):
    data = payload if isinstance(payload, bytes) else _npy(payload)
    r = client.post("/v1/classify/points", files={"points": ("c.bin", data)})
    assert r.status_code == status, r.text
    assert r.json()["code"] == code


def _npy_claiming(shape, payload_bytes: int) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "<u2", "fortran_order": False, "shape": shape}
    )
    return buf.getvalue() + b"\0" * payload_bytes


def test_an_npy_header_claiming_a_million_frames_is_refused_before_allocation(client):
    cap = sphere_capture(n_frames=2)
    depth = _npy_claiming((1_000_000, 480, 640), 1024)
    r = client.post("/v1/classify", data={"meta": _meta(cap)}, files={"depth": ("d.npy", depth)})
    assert r.status_code == 422 and r.json()["code"] == "invalid_capture"
    assert "claims shape (1000000, 480, 640)" in r.json()["message"]


def test_an_npz_member_claiming_more_than_it_holds_is_refused(client):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("depth.npy", _npy_claiming((50_000, 480, 640), 64))
    cap = sphere_capture(n_frames=2)
    r = client.post(
        "/v1/classify", data={"meta": _meta(cap)}, files={"depth": ("d.npz", buf.getvalue())}
    )
    assert r.status_code == 422 and "claims shape (50000, 480, 640)" in r.json()["message"]


def test_meta_nested_a_hundred_thousand_deep_is_invalid_meta(client):
    r = client.post(
        "/v1/classify",
        data={"meta": "[" * 100_000 + "]" * 100_000},
        files={"depth": ("d.npy", _npy(np.zeros((2, 120, 160), np.uint16)))},
    )
    assert r.status_code == 422 and r.json()["code"] == "invalid_meta"


def test_the_start_up_warm_up_runs_every_stage_of_a_classification(tiny_bundle):
    from service.bundle import load_bundle
    from service.warmup import warm_up

    stages = set(warm_up(load_bundle(tiny_bundle, threads=1)).ms)
    assert stages == {"segment", "support", "fuse", "sample_knn", "encode", "classify"}


def test_the_full_size_warm_up_runs_a_robots_capture_through_every_stage(tiny_bundle):
    from service.api.warm import FULL_SIZE, FULL_SIZE_VIEWS, warm_full_size
    from service.bundle import load_bundle

    assert (FULL_SIZE.width, FULL_SIZE.height, FULL_SIZE_VIEWS) == (640, 480, 36)
    stages = set(warm_full_size(load_bundle(tiny_bundle, threads=1)).ms)
    assert stages == {"decode", "segment", "support", "fuse", "sample_knn", "encode", "classify"}


def test_the_full_size_pass_runs_by_default_on_a_request_thread_before_ready(
    tiny_bundle, monkeypatch
):

    from service.api import app as app_module

    calls = []
    released = []
    real = app_module.warm_full_size

    def recorded(bundle, release_pages):
        calls.append((threading.current_thread(), release_pages))
        return real(bundle, release_pages)

    def release():
        released.append(threading.current_thread())
        return 0

    monkeypatch.setattr(app_module, "warm_full_size", recorded)
    monkeypatch.setattr(app_module, "release_start_up_pages", release)
    with TestClient(create_app(Settings(bundle_dir=tiny_bundle))) as c:
        assert c.get("/v2/health/ready").status_code == 200
    assert len(calls) == 1 and calls[0][0] is not threading.main_thread()
    assert calls[0][0].name.startswith("AnyIO worker thread") and calls[0][1] is True
    assert released == []  # the full-size pass releases the pages itself (api.warm)
    calls.clear()
    off = Settings(bundle_dir=tiny_bundle, warm_up_full_size=False)
    with TestClient(create_app(off)) as c:
        assert c.get("/v2/health/ready").status_code == 200
    assert calls == [] and len(released) == 1  # the small warm-up still releases them
    released.clear()
    neither = Settings(bundle_dir=tiny_bundle, warm_up_full_size=False,
                       release_start_up_pages=False)  # fmt: skip
    with TestClient(create_app(neither)) as c:
        assert c.get("/v2/health/ready").status_code == 200
    assert calls == [] and released == []


def test_the_full_size_pass_releases_the_start_up_pages_then_runs_again(tiny_bundle, monkeypatch):
    from service.api import warm
    from service.bundle import load_bundle

    order = []
    real_pass = warm._full_size_pass
    monkeypatch.setattr(warm, "_full_size_pass", lambda b: order.append("pass") or real_pass(b))
    monkeypatch.setattr(warm, "release_start_up_pages", lambda: order.append("release") or 0)
    monkeypatch.setattr(warm, "release_free_memory", lambda: order.append("trim") or True)
    bundle = load_bundle(tiny_bundle, threads=1)
    warm.warm_full_size(bundle)
    assert order == ["pass", "trim", "release", "pass", "trim"]
    order.clear()
    warm.warm_full_size(bundle, release_pages=False)
    assert order == ["pass", "trim"]


def test_a_failing_full_size_pass_leaves_the_service_unready(tiny_bundle, monkeypatch):
    from service.api import app as app_module

    def failing(bundle, release_pages):
        raise RuntimeError("no memory for a VGA capture")

    monkeypatch.setattr(app_module, "warm_full_size", failing)
    with TestClient(create_app(Settings(bundle_dir=tiny_bundle, warm_up_full_size=True))) as c:
        r = c.get("/v2/health/ready")
    assert r.status_code == 503
    assert "no memory for a VGA capture" in r.text


def _classify(client, capture, **extra):
    r = client.post(
        "/v1/classify",
        data={"meta": _meta(capture, **extra)},
        files={"depth": ("d.npy", _npy(_mm(capture)))},
    )
    assert r.status_code == 200, r.text
    return r.json()


def test_a_confidence_threshold_above_the_top_probability_abstains_and_keeps_the_answer(
    client, capture
):
    plain = _classify(client, capture)
    top = max(plain["probabilities"].values())
    assert plain["abstained"] is False
    above = _classify(client, capture, confidence_threshold=min(1.0, top + 1e-6))
    below = _classify(client, capture, confidence_threshold=top - 1e-6)
    assert above["abstained"] is True and below["abstained"] is False
    assert above["label"] == below["label"] == plain["label"]
    assert above["probabilities"] == plain["probabilities"]


def test_a_confidence_threshold_outside_zero_to_one_is_invalid_meta(client, capture):
    r = client.post(
        "/v1/classify",
        data={"meta": _meta(capture, confidence_threshold=1.5)},
        files={"depth": ("d.npy", _npy(_mm(capture)))},
    )
    assert r.status_code == 422 and r.json()["code"] == "invalid_meta", r.text


def test_points_route_abstains_below_its_threshold_query(client, capture):
    pts = np.random.default_rng(0).normal(size=(3000, 3)).astype(np.float32) * 0.1
    files = {"points": ("c.npy", _npy(pts))}
    plain = client.post("/v1/classify/points", files=files).json()
    top = max(plain["probabilities"].values())
    r = client.post(f"/v1/classify/points?confidence_threshold={top + 1e-6}", files=files)
    assert r.status_code == 200 and r.json()["abstained"] is True
    bad = client.post("/v1/classify/points?confidence_threshold=-1", files=files)
    assert bad.status_code == 422 and bad.json()["code"] == "invalid_request"


def test_the_clients_request_id_comes_back_in_the_header_the_body_and_the_log(
    client, capture, caplog
):
    files = {"depth": ("d.npy", _npy(_mm(capture)))}
    with caplog.at_level("INFO", logger="service.requests"):
        r = client.post("/v1/classify", data={"meta": _meta(capture)}, files=files,
                        headers={"X-Request-ID": "robot-7.turn_42"})  # fmt: skip
    assert r.status_code == 200
    assert r.headers["x-request-id"] == r.json()["request_id"] == "robot-7.turn_42"
    assert any("robot-7.turn_42 POST /v1/classify 200" in m for m in caplog.messages)


def test_a_missing_or_unusable_request_id_is_replaced_by_a_fresh_one_even_on_refusals(client):
    a = client.get("/v2/health/live")
    b = client.get("/v2/health/live", headers={"X-Request-ID": "no spaces allowed"})
    ids = {a.headers["x-request-id"], b.headers["x-request-id"]}
    assert len(ids) == 2 and all(len(i) == 32 for i in ids)
    refused = client.post("/v1/classify", content=b"x" * 9_000_000,
                          headers={"content-type": "multipart/form-data; boundary=b"})  # fmt: skip
    assert refused.status_code == 413 and len(refused.headers["x-request-id"]) == 32


def test_a_refusal_for_lack_of_a_worker_is_503_overloaded_with_retry_after(tiny_bundle, capture):
    settings = Settings(bundle_dir=tiny_bundle, max_concurrent_requests=0, queue_wait_s=0.05)
    with TestClient(create_app(settings)) as c:
        r = c.post("/v1/classify", data={"meta": _meta(capture)},
                   files={"depth": ("d.npy", _npy(_mm(capture)))})  # fmt: skip
    assert r.status_code == 503 and r.json()["code"] == "overloaded"
    assert r.headers["retry-after"] == "1"


def test_a_burst_waits_in_a_short_bounded_queue_and_only_the_overflow_is_refused():
    state = ModelState(slots=threading.BoundedSemaphore(1), max_queued=1, queue_wait_s=5.0)
    assert state.acquire()  # the one slot is taken
    waited: list[bool] = []
    waiter = threading.Thread(target=lambda: waited.append(state.acquire()))
    waiter.start()
    deadline = time.monotonic() + 5
    while state.queued == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert state.queued == 1
    assert not state.acquire()  # the queue is full: refused at once, not after the wait
    state.slots.release()  # the running request ends; the queued one gets its slot
    waiter.join(5)
    assert waited == [True] and state.queued == 0
    short = ModelState(slots=threading.BoundedSemaphore(1), max_queued=4, queue_wait_s=0.05)
    assert short.acquire() and not short.acquire()  # the wait runs out
    assert short.queued == 0


@pytest.mark.parametrize("fault", ["missing", "unreadable"])
def test_a_missing_or_unreadable_classifier_leaves_the_service_up_unready_with_a_log_line(
    tiny_bundle, tmp_path, caplog, fault
):
    from service.bundle import sha256_file

    bad = tmp_path / fault
    shutil.copytree(tiny_bundle, bad)
    target = bad / "classifier.joblib"
    if fault == "missing":
        target.unlink()
    else:  # garbage whose hash the manifest is told, so only the unpickling can fail
        target.write_bytes(b"not a pickle at all")
        manifest = json.loads((bad / "bundle.json").read_text())
        manifest["files"]["classifier.joblib"] = sha256_file(target)
        (bad / "bundle.json").write_text(json.dumps(manifest))
    with caplog.at_level("ERROR"), TestClient(create_app(Settings(bundle_dir=bad))) as c:
        assert c.get("/v2/health/live").status_code == 200
        r = c.get("/v2/health/ready")
        assert r.status_code == 503 and r.json()["code"] == "not_ready"
        assert "classifier.joblib" in r.json()["message"]
    assert any("classifier.joblib" in rec.getMessage() for rec in caplog.records)


def test_the_service_runs_blas_on_one_thread(tiny_bundle):
    """OpenBLAS's idle worker spins after each call and takes a core from segmentation and
    fusion (`service.runtime`): the app holds BLAS to one thread before it warms up."""
    from threadpoolctl import threadpool_info, threadpool_limits

    threadpool_limits(limits=2, user_api="blas")
    assert any(i["num_threads"] == 2 for i in threadpool_info() if i["user_api"] == "blas")
    with TestClient(create_app(Settings(bundle_dir=tiny_bundle))) as c:
        assert c.get("/v2/health/ready").status_code == 200
        blas = [i for i in threadpool_info() if i["user_api"] == "blas"]
        assert blas and all(i["num_threads"] == 1 for i in blas)
