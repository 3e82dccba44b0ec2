"""The Python client and the garment-classify command against the app (tiny bundle)."""

from __future__ import annotations

import io
import json
import shutil

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.client import GarmentClient, ServiceAnswerError, bar_chart, load_capture, main
from service.settings import Settings
from tests.conftest import SAMPLE_CAPTURE


@pytest.fixture(scope="module")
def http(tiny_bundle):
    with TestClient(create_app(Settings(bundle_dir=tiny_bundle))) as c:
        yield c


def test_the_client_gets_the_same_answer_as_a_plain_post(http):
    meta = (SAMPLE_CAPTURE / "meta.json").read_text()
    depth = (SAMPLE_CAPTURE / "depth.npz").read_bytes()
    plain = http.post("/v1/classify", data={"meta": meta},
                      files={"depth": ("depth.npz", depth)}).json()  # fmt: skip
    answer = GarmentClient("http://testserver", http=http).classify_path(SAMPLE_CAPTURE)
    assert answer["label"] == plain["label"] and answer["probabilities"] == plain["probabilities"]


def test_an_npz_capture_with_meta_inside_and_a_png_folder_load_to_the_same_capture(tmp_path, http):
    meta = (SAMPLE_CAPTURE / "meta.json").read_text()
    with np.load(SAMPLE_CAPTURE / "depth.npz") as npz:
        depth = npz["depth"]
    np.savez(tmp_path / "cap.npz", depth=depth, meta=meta)
    folder = tmp_path / "pngs"
    folder.mkdir()
    shutil.copy(SAMPLE_CAPTURE / "meta.json", folder / "meta.json")
    from PIL import Image

    for i, frame in enumerate(depth[:4]):
        Image.fromarray(frame).save(folder / f"frame_{i:03d}.png")
    m, parts = load_capture(tmp_path / "cap.npz")
    assert json.loads(m) == json.loads(meta)
    assert np.array_equal(np.load(io.BytesIO(parts[0][1])), depth)
    _, pngs = load_capture(folder)
    assert [p[0] for p in pngs] == [f"frame_{i:03d}.png" for i in range(4)]
    client = GarmentClient("http://testserver", http=http)
    assert client.classify_path(tmp_path / "cap.npz")["label"]


def test_a_refusal_carries_the_services_code_and_sentence(http):
    client = GarmentClient("http://testserver", http=http)
    with pytest.raises(ServiceAnswerError) as info:
        client.classify({"depth_unit": "mm"}, [("d.npy", b"\x93NUMPY", "application/octet-stream")])
    assert info.value.status == 422 and info.value.code == "invalid_meta"
    assert "intrinsics" in info.value.message


def test_the_command_prints_a_bar_chart_or_json_and_exits_2_on_a_refusal(http, capsys, tmp_path):
    assert main([str(SAMPLE_CAPTURE), "--url", "http://testserver"], http=http) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{SAMPLE_CAPTURE}: ") and "█" in out
    assert main([str(SAMPLE_CAPTURE), "--json", "--confidence-threshold", "1.0"], http=http) == 0
    line = json.loads(capsys.readouterr().out)
    assert line["abstained"] is True and line["capture"] == str(SAMPLE_CAPTURE)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "meta.json").write_text("{}")
    (bad / "depth.npy").write_bytes(b"\x93NUMPY")
    assert main([str(bad), "--json"], http=http) == 2
    assert json.loads(capsys.readouterr().out)["code"] == "invalid_meta"


def test_bars_are_proportional_and_sorted():
    lines = bar_chart({"a": 0.2, "b": 0.6}).splitlines()
    assert lines[0].split()[0] == "b" and lines[1].split()[0] == "a"
    assert lines[0].count("█") == 3 * lines[1].count("█")


def test_streaming_every_frame_through_a_session_ends_with_the_one_shot_answer(http):
    client = GarmentClient("http://testserver", http=http)
    whole = client.classify_path(SAMPLE_CAPTURE)
    steps = client.stream_path(SAMPLE_CAPTURE, batch=7, until_settled=False)
    n = len(json.loads((SAMPLE_CAPTURE / "meta.json").read_text())["T_world_gripper"])
    assert [s["n_views"] for s in steps] == list(range(7, n, 7)) + [n]
    assert steps[-1]["probabilities"] == whole["probabilities"]
    assert all(s["turn_deg"] <= t["turn_deg"] for s, t in zip(steps, steps[1:], strict=False))
    assert len(http.app.state.sessions) == 0  # closed at the end


def test_the_command_streams_a_capture_and_says_how_many_views_it_took(http, capsys):
    assert main(["--stream", "10", "--json", str(SAMPLE_CAPTURE)], http=http) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer["label"] and answer["n_views"] >= 10 and "settled" in answer
