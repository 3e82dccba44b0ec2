"""Sessions through the app: open, add frames in batches, the answer so far, close; the caps
(sessions, idle time, memory) answer with their codes and lose nothing already accepted."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.pipeline.capture import Capture
from service.settings import Settings
from tests.conftest import sphere_capture
from tests.service.api.test_app import _meta, _mm, _npy


@pytest.fixture(scope="module")
def turn() -> Capture:
    return sphere_capture(n_frames=12)


def _app(tiny_bundle, **limits) -> TestClient:
    return TestClient(create_app(Settings(bundle_dir=tiny_bundle, max_body_bytes=8_000_000,
                                          **limits)))  # fmt: skip


def _open(client, cap: Capture, **extra):
    spec = json.loads(_meta(cap, **extra))
    spec.pop("T_world_gripper")
    return client.post("/v1/sessions", json=spec)


def _add(client, sid: str, cap: Capture, frames, with_camera: bool = False):
    frames = list(frames)
    meta = {"T_world_gripper": cap.T_world_gripper[frames].tolist()}
    if with_camera:
        meta["T_world_camera"] = cap.T_world_camera[frames].tolist()
    return client.post(f"/v1/sessions/{sid}/frames", data={"meta": json.dumps(meta)},
                       files={"depth": ("d.npy", _npy(_mm(cap)[frames]))})  # fmt: skip


def test_a_session_streamed_in_batches_ends_with_the_one_shot_answer(tiny_bundle, turn):
    with _app(tiny_bundle) as client:
        r = _open(client, turn)
        assert r.status_code == 201, r.text
        sid = r.json()["session_id"]
        answers = [_add(client, sid, turn, b) for b in ([0], [1, 2, 3], range(4, 12))]
        assert all(a.status_code == 200 for a in answers), [a.text for a in answers]
        bodies = [a.json() for a in answers]
        assert [b["n_views"] for b in bodies] == [1, 4, 12]
        assert bodies[0]["turn_deg"] == 0 and bodies[-1]["turn_deg"] == pytest.approx(330.0)
        one_shot = client.post("/v1/classify", data={"meta": _meta(turn)},
                               files={"depth": ("d.npy", _npy(_mm(turn)))}).json()  # fmt: skip
        last = bodies[-1]
        assert last["label"] == one_shot["label"]
        assert last["probabilities"] == one_shot["probabilities"]
        assert last["n_points_fused"] == one_shot["n_points_fused"]
        assert client.get(f"/v1/sessions/{sid}").json()["n_views"] == 12
        assert client.delete(f"/v1/sessions/{sid}").status_code == 200
        gone = _add(client, sid, turn, [0])
        assert gone.status_code == 404 and gone.json()["code"] == "session_not_found"


def test_a_moving_camera_sends_its_pose_with_every_batch(tiny_bundle, turn):
    with _app(tiny_bundle) as client:
        spec = json.loads(_meta(turn))
        spec.pop("T_world_gripper")
        spec.pop("T_world_camera")
        sid = client.post("/v1/sessions", json=spec).json()["session_id"]
        missing = _add(client, sid, turn, [0])
        assert missing.status_code == 422 and missing.json()["code"] == "invalid_meta"
        ok = _add(client, sid, turn, range(6), with_camera=True)
        assert ok.status_code == 200 and ok.json()["n_views"] == 6


def test_too_few_points_so_far_is_an_answer_without_a_label(tiny_bundle, turn):
    blank = Capture(np.zeros_like(turn.depth_m[:1]), turn.intrinsics, turn.T_world_camera[:1],
                    turn.T_world_gripper[:1])  # fmt: skip
    with _app(tiny_bundle) as client:
        sid = _open(client, turn).json()["session_id"]
        r = _add(client, sid, blank, [0])
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["label"] is None and body["probabilities"] is None and not body["settled"]
        assert body["n_views"] == 1 and "region" in body["note"]


def test_the_session_cap_is_a_503_with_retry_after(tiny_bundle, turn):
    with _app(tiny_bundle, max_sessions=2) as client:
        assert [_open(client, turn).status_code for _ in range(2)] == [201, 201]
        r = _open(client, turn)
        assert r.status_code == 503 and r.json()["code"] == "too_many_sessions"
        assert r.headers["retry-after"]


def test_an_idle_session_is_closed_and_frees_its_slot(tiny_bundle, turn):
    with _app(tiny_bundle, max_sessions=1) as client:
        store = client.app.state.sessions
        now = [0.0]
        store.clock = lambda: now[0]
        sid = _open(client, turn).json()["session_id"]
        now[0] = store.idle_s + 1.0
        assert client.get(f"/v1/sessions/{sid}").status_code == 404
        assert _open(client, turn).status_code == 201


def test_the_memory_cap_refuses_new_frames_and_keeps_the_old(tiny_bundle, turn):
    with _app(tiny_bundle) as client:
        sid = _open(client, turn).json()["session_id"]
        first = _add(client, sid, turn, range(4)).json()
        held = client.get(f"/v1/sessions/{sid}").json()["held_bytes"]
        client.app.state.sessions.max_bytes = held + 1
        r = _add(client, sid, turn, range(4, 8))
        assert r.status_code == 413 and r.json()["code"] == "session_full"
        assert client.get(f"/v1/sessions/{sid}").json()["n_views"] == 4
        client.app.state.sessions.max_bytes = 10 * held
        again = _add(client, sid, turn, [])  # an empty batch is refused as invalid
        assert again.status_code == 422
        assert client.get(f"/v1/sessions/{sid}").json()["n_views"] == first["n_views"]


def test_a_bad_batch_is_refused_and_the_session_goes_on(tiny_bundle, turn):
    with _app(tiny_bundle) as client:
        sid = _open(client, turn).json()["session_id"]
        assert _add(client, sid, turn, range(3)).status_code == 200
        bad = client.post(f"/v1/sessions/{sid}/frames", data={"meta": json.dumps(
            {"T_world_gripper": turn.T_world_gripper[:2].tolist()})},
            files={"depth": ("d.npy", _npy(_mm(turn)[:3]))})  # fmt: skip
        assert bad.status_code == 422 and bad.json()["code"] == "invalid_capture"
        not_multipart = client.post(f"/v1/sessions/{sid}/frames", content=b"{}")
        assert not_multipart.status_code == 415
        assert _add(client, sid, turn, range(3, 6)).json()["n_views"] == 6


def test_a_session_that_is_adding_frames_refuses_a_second_batch(tiny_bundle, turn):
    with _app(tiny_bundle) as client:
        sid = _open(client, turn).json()["session_id"]
        session = client.app.state.sessions.get(sid)
        with session.busy:
            r = _add(client, sid, turn, [0])
        assert r.status_code == 409 and r.json()["code"] == "session_busy"
        assert _add(client, sid, turn, [0]).status_code == 200


def test_pose_refinement_is_asked_for_in_meta_and_reported_on_both_routes(tiny_bundle, turn):
    with _app(tiny_bundle) as client:
        meta = json.loads(_meta(turn))
        plain = client.post("/v1/classify", data={"meta": json.dumps(meta)},
                            files={"depth": ("d.npy", _npy(_mm(turn)))}).json()  # fmt: skip
        assert plain["pose_refinement"] is None and "refine" not in plain["timings_ms"]
        meta["refine_poses"] = True
        asked = client.post("/v1/classify", data={"meta": json.dumps(meta)},
                            files={"depth": ("d.npy", _npy(_mm(turn)))}).json()  # fmt: skip
        report = asked["pose_refinement"]
        assert set(report) >= {"applied", "reason", "translation_m", "rotation_deg", "views"}
        assert "refine" in asked["timings_ms"]
        if not report["applied"] and not report["swing_views"]:  # nothing moved: the same answer
            assert asked["probabilities"] == plain["probabilities"]
        sid = _open(client, turn, refine_poses=True).json()["session_id"]
        answer = _add(client, sid, turn, range(12)).json()
        # The same fit on both routes; only the one-shot route segments the capture again at
        # the corrected poses (a session keeps each frame's crop, not its depth).
        streamed, one_shot = dict(answer["pose_refinement"]), dict(report)
        assert streamed.pop("resegmented") is False
        resegmented = one_shot.pop("resegmented")
        assert streamed == one_shot
        if not resegmented:
            assert answer["probabilities"] == asked["probabilities"]


def test_an_abandoned_session_is_swept_without_another_session_request(tiny_bundle, turn):
    import asyncio

    from service.api.app import _sweep_sessions
    from service.api.metrics import Metrics
    from service.api.sessions import SessionStore
    from service.pipeline.flow import Preprocessing
    from service.pipeline.session import PartialCapture

    store = SessionStore(max_sessions=2, idle_s=4.0, max_bytes=1 << 20)
    now = [0.0]
    store.clock = lambda: now[0]
    prep = Preprocessing()
    store.open(None, PartialCapture(turn.intrinsics, prep, prep.region))  # type: ignore[arg-type]
    now[0] = 10.0
    metrics = Metrics()

    async def one_sweep() -> None:
        task = asyncio.create_task(_sweep_sessions(store, metrics))
        await asyncio.sleep(1.2)  # the sweep runs every max(1 s, idle / 4)
        task.cancel()

    asyncio.run(one_sweep())
    assert store._sessions == {}
    assert metrics.sessions_open._value.get() == 0
