"""Sessions over real HTTP: what an answer costs while the wrist turns, and what a session holds.

    python benchmarks/sessions.py --repeats 3

Starts `python -m service` on the default bundle and streams two captures through
`/v1/sessions`, one frame a request, every frame (the stopping rule is reported, not obeyed):
the committed sample (36 views) and the realistic scene of `benchmarks/scene_latency.py` (36
VGA views, floor, wall and table in view). For each answer: the server's time per stage, the
client's wall time, the frames held and the bytes they take; then one `/v1/classify` of the
whole capture for comparison. Writes `reports/sessions.json` and `reports/sessions.md`.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import sys
import time
from pathlib import Path

import httpx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.scene_latency import _meta, _mm, scene_capture  # noqa: E402
from benchmarks.served import served, write_report  # noqa: E402
from model_export.sensor.upload import read_wire  # noqa: E402
from service.pipeline.capture import Capture  # noqa: E402


def _npy(frames: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, frames)
    return buf.getvalue()


def stream(http: httpx.Client, url: str, capture: Capture) -> dict:
    """One session, one frame a request; per answer: views, server ms, client ms, held bytes."""
    meta = _meta(capture)
    spec = {k: v for k, v in meta.items() if k not in ("T_world_gripper", "T_world_camera")}
    fixed = bool((capture.T_world_camera == capture.T_world_camera[0]).all())
    if fixed:
        spec["T_world_camera"] = capture.T_world_camera[0].tolist()
    sid = http.post(f"{url}/v1/sessions", json=spec).raise_for_status().json()["session_id"]
    depth = _mm(capture)
    steps = []
    for i in range(capture.n_frames):
        frame_meta = {"T_world_gripper": [capture.T_world_gripper[i].tolist()]}
        if not fixed:
            frame_meta["T_world_camera"] = [capture.T_world_camera[i].tolist()]
        t = time.perf_counter()
        r = http.post(f"{url}/v1/sessions/{sid}/frames", data={"meta": json.dumps(frame_meta)},
                      files={"depth": ("d.npy", _npy(depth[i : i + 1]))})  # fmt: skip
        wall = (time.perf_counter() - t) * 1000
        body = r.raise_for_status().json()
        held = http.get(f"{url}/v1/sessions/{sid}").json()["held_bytes"]
        steps.append({"views": body["n_views"], "label": body["label"], "settled": body["settled"],
                      "turn_deg": body["turn_deg"], "client_ms": round(wall, 1),
                      "server_ms": body["timings_ms"], "held_bytes": held})  # fmt: skip
    http.delete(f"{url}/v1/sessions/{sid}")
    t = time.perf_counter()
    one = http.post(f"{url}/v1/classify", data={"meta": json.dumps(meta)},
                    files={"depth": ("d.npy", _npy(depth))}).raise_for_status().json()  # fmt: skip
    return {"steps": steps, "one_shot": {"client_ms": round((time.perf_counter() - t) * 1000, 1),
                                         "server_ms": one["timings_ms"], "label": one["label"],
                                         "probabilities": one["probabilities"]}}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    captures = {"sample (36 views)": read_wire(REPO / "samples" / "capture"),
                "scene (36 VGA views, floor, wall, table)": scene_capture(36)}  # fmt: skip
    report: dict = {"command": "python benchmarks/sessions.py " + " ".join(sys.argv[1:]),
                    "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "repeats": a.repeats, "captures": {}}  # fmt: skip
    with served() as (url, _), httpx.Client(timeout=120) as http:
        for name, cap in captures.items():
            runs = [stream(http, url, cap) for _ in range(a.repeats)]
            n = cap.n_frames
            per_view = []
            for i in range(n):
                server = [r["steps"][i]["server_ms"]["total"] for r in runs]
                client_ms = [r["steps"][i]["client_ms"] for r in runs]
                per_view.append({"views": i + 1, "server_ms_p50": float(np.median(server)),
                                 "client_ms_p50": float(np.median(client_ms)),
                                 "held_bytes": runs[0]["steps"][i]["held_bytes"],
                                 "label": runs[0]["steps"][i]["label"],
                                 "settled": runs[0]["steps"][i]["settled"]})  # fmt: skip
            settled = next((s["views"] for s in per_view if s["settled"]), None)
            last = runs[0]["steps"][-1]
            report["captures"][name] = {
                "frames": n,
                "per_view": per_view,
                "first_settled_at_view": settled,
                "streamed_total_client_ms_p50": float(np.median(
                    [sum(s["client_ms"] for s in r["steps"]) for r in runs])),
                "one_shot_client_ms_p50": float(np.median(
                    [r["one_shot"]["client_ms"] for r in runs])),
                "one_shot_server_ms_p50": float(np.median(
                    [r["one_shot"]["server_ms"]["total"] for r in runs])),
                "last_answer_equals_one_shot": all(
                    r["steps"][-1]["label"] == r["one_shot"]["label"] for r in runs),
                "held_mb_at_end": round(last["held_bytes"] / 2**20, 2),
            }  # fmt: skip
            e = report["captures"][name]
            print(f"{name}: last answer {per_view[-1]['server_ms_p50']:.0f} ms server "
                  f"(one-shot {e['one_shot_server_ms_p50']:.0f} ms), first answer "
                  f"{per_view[0]['server_ms_p50']:.0f} ms, held {e['held_mb_at_end']} MB, "
                  f"settled at view {settled}", flush=True)  # fmt: skip
    write_report("sessions", report, markdown(report))


def markdown(r: dict) -> str:
    lines = ["# Sessions: an answer while the wrist turns", "",
             f"Measured by `{r['command']}` on {r['cores']} CPU cores (synthetic captures): one "
             "frame a request over real HTTP through uvicorn, every frame sent; medians of "
             f"{r['repeats']} sessions.", "",
             "| capture | answer after 1 view | after 10 | after the last | one-shot request "
             "| frames held at the end | settled at view | last answer = one-shot |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, e in r["captures"].items():
        pv = e["per_view"]
        lines.append(
            f"| {name} | {pv[0]['server_ms_p50']:.0f} ms | {pv[9]['server_ms_p50']:.0f} ms | "
            f"{pv[-1]['server_ms_p50']:.0f} ms | {e['one_shot_server_ms_p50']:.0f} ms | "
            f"{e['held_mb_at_end']} MB | {e['first_settled_at_view'] or 'not settled'} | "
            f"{e['last_answer_equals_one_shot']} |"
        )
    lines += ["", "Server time per answer (ms). Each answer segments its new frame and fuses every "
              "frame held with the one-shot route's function, so an answer's cost grows with the "
              "views held; the TSDF is not kept between answers (an open3d voxel grid "
              "preallocates about 32 MB, held per open session it would cost more than it saves).",
              ""]  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    main()
