"""Latency on realistic scenes over real HTTP, and the gain of segmenting before fusing.

    python benchmarks/scene_latency.py [--repeats 20] [--bundle bundles/default]

The captures are rendered by the project's own virtual sensor (synthetic: a T-shirt of item seed
990002, in no training set), as a cell that is not kept clear would give them: a Kinect-v1-like
VGA camera mounted 0.4 m above the gripper and looking down at the garment, 1.6 m from the wrist
axis; the gripper 1.3 m above the floor, so the floor lies inside the default region (1.7 m
below the gripper); a wall 0.4 m behind the axis, also inside it; a table beside the garment.
36 and 90 views of one wrist turn.

`python -m service` is started on a free loopback port. Each capture is posted `--repeats`
times (after one warm-up) on two routes:
- multipart: `meta` and one uncompressed `.npy` uint16 stack, as robots send it with httpx;
- binary: the Open Inference Protocol's binary tensor extension through `tritonclient.http`.
For each, the client's wall time and the server's stage times (the multipart answer's
`timings_ms`) as p50 / p90 / p99.

The naive path, in the same run and process: every frame integrated whole into the same TSDF
(KinectFusion without segmentation: the room, the floor and the table fused too), against the
service's segment + support + fuse on the same frames; the gain is their ratio. Prints the
figures and writes reports/scene_latency.json and reports/scene_latency.md.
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
import tritonclient.http as triton

if __package__ in (None, ""):  # run as a script: the repository's root is not on the path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.served import served, write_report  # noqa: E402
from model_export.garments.hanging import hang_garment, make_item  # noqa: E402
from model_export.sensor.render import render_capture
from model_export.sensor.rig import SensorRig
from model_export.sensor.scene import SceneLayout
from service.bundle import load_bundle
from service.pipeline.capture import Capture
from service.pipeline.flow import Preprocessing, fuse_capture, segment_and_cut, segment_capture
from service.pipeline.fusion import FusionConfig, fuse_crops, gravity_frame_poses
from service.pipeline.segment import Crop
from service.pipeline.support import cut_support, find_support_planes
from service.runtime import hold_blas_to_one_thread

REPO = Path(__file__).resolve().parent.parent
VIEWS = (36, 90)
ITEM = ("tshirt", 990_002)


def scene_capture(n_views: int) -> Capture:
    """The benchmark's capture: see the module's docstring."""
    item = make_item(*ITEM)
    hung = hang_garment(item, "random", 1)
    rig = SensorRig(
        n_views=n_views,
        distance_m=1.6,
        gripper_height_m=1.3,
        camera_height_m=1.7,
        aim_below_gripper_m=0.45,
        scene=SceneLayout(
            wall_behind_axis_m=0.4, table=True, table_y_m=0.75, table_x_m=0.1, table_height_m=0.75
        ),  # fmt: skip
    )
    return render_capture(hung.vertices_gripper_m, hung.faces, rig, np.random.default_rng(5))


def _mm(capture: Capture) -> np.ndarray:
    return np.round(np.nan_to_num(capture.depth_m) * 1000.0).clip(0, 65535).astype(np.uint16)


def _meta(capture: Capture) -> dict:
    i = capture.intrinsics
    return {
        "intrinsics": {"fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy,
                       "width": i.width, "height": i.height},
        "depth_unit": "mm",
        "T_world_camera": capture.T_world_camera.tolist(),
        "T_world_gripper": capture.T_world_gripper.tolist(),
    }  # fmt: skip


def naive_points(capture: Capture, config: FusionConfig) -> np.ndarray:
    """Every frame integrated whole, in the gripper frame, with the service's TSDF settings."""
    crops = [Crop.of_image(d, capture.intrinsics, np.zeros(3)) for d in capture.depth_m]
    T_G_camera = gravity_frame_poses(capture.T_world_camera, capture.T_world_gripper)
    return fuse_crops(crops, T_G_camera, config)


def segment_paths_ms(capture: Capture, prep: Preprocessing, repeats: int = 7) -> tuple:
    """Median ms of segmenting with the support planes cut in the same pass (`fuse_capture`'s
    path) and of the reference path (segment every frame, then search and cut), interleaved in
    one process so the machine's drift falls on both; the crops are checked to be the same."""
    fast, slow = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        crops, planes = segment_and_cut(capture, prep.region, prep.support)
        fast.append((time.perf_counter() - t) * 1000)
        t = time.perf_counter()
        segmented = segment_capture(capture, prep.region)
        found = find_support_planes(segmented, None, prep.support)
        cut = [cut_support(c, found, prep.support.margin_m) for c in segmented]
        slow.append((time.perf_counter() - t) * 1000)
    same = planes == found and all(
        (a is None and b is None)
        or (a is not None and b is not None and np.array_equal(a.points_m, b.points_m))
        for a, b in zip(crops, cut, strict=True)
    )
    if not same:
        raise AssertionError("the one-pass segmentation and the reference path differ")
    return round(float(np.median(fast)), 1), round(float(np.median(slow)), 1)


def _pct(values: list[float]) -> dict[str, float]:
    v = np.asarray(values)
    return {f"p{q}": round(float(np.percentile(v, q)), 1) for q in (50, 90, 99)}


def post_multipart(http: httpx.Client, url: str, meta: dict, depth: np.ndarray) -> tuple:
    buf = io.BytesIO()
    np.save(buf, depth)
    t = time.perf_counter()
    r = http.post(f"{url}/v1/classify", data={"meta": json.dumps(meta)},
                  files={"depth": ("depth.npy", buf.getvalue(), "application/octet-stream")},
                  )  # fmt: skip
    wall = (time.perf_counter() - t) * 1000
    r.raise_for_status()
    return wall, r.json()


def post_binary(client: triton.InferenceServerClient, model: str, capture: Capture,
                depth: np.ndarray) -> tuple:  # fmt: skip
    i = capture.intrinsics
    arrays = {
        "depth": depth,
        "intrinsics": np.array([i.fx, i.fy, i.cx, i.cy]),
        "T_world_camera": capture.T_world_camera,
        "T_world_gripper": capture.T_world_gripper,
    }
    inputs = []
    for name, a in arrays.items():
        x = triton.InferInput(name, list(a.shape), "UINT16" if a.dtype == np.uint16 else "FP64")
        x.set_data_from_numpy(a, binary_data=True)
        inputs.append(x)
    outputs = [triton.InferRequestedOutput(n, binary_data=True) for n in ("probabilities", "label")]
    t = time.perf_counter()
    result = client.infer(model, inputs, outputs=outputs)
    wall = (time.perf_counter() - t) * 1000
    return wall, result.as_numpy("label")[0].decode()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--bundle", type=Path, default=REPO / "bundles" / "default")
    a = ap.parse_args()
    bundle = load_bundle(a.bundle, threads=2)
    hold_blas_to_one_thread()  # the in-process comparisons run as the service does
    captures = {n: scene_capture(n) for n in VIEWS}
    report: dict = {"command": "python benchmarks/scene_latency.py " + " ".join(sys.argv[1:]),
                    "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "bundle": bundle.bundle_id, "repeats": a.repeats, "captures": {}}  # fmt: skip
    for n, cap in captures.items():
        ours, naive = [], []
        for _ in range(3):
            t = time.perf_counter()
            pts = fuse_capture(cap, bundle.preprocessing)
            ours.append((time.perf_counter() - t) * 1000)
            t = time.perf_counter()
            whole = naive_points(cap, bundle.preprocessing.fusion)
            naive.append((time.perf_counter() - t) * 1000)
        one_pass, reference = segment_paths_ms(cap, bundle.preprocessing)
        report["captures"][f"{n} views"] = {
            "segment_support_one_pass_ms": one_pass,
            "segment_support_reference_ms": reference,
            "frames": n, "size": f"{cap.intrinsics.width}x{cap.intrinsics.height}",
            "naive_ms": round(float(np.median(naive)), 1),
            "ours_ms": round(float(np.median(ours)), 1),
            "naive_over_ours": round(float(np.median(naive) / np.median(ours)), 2),
            "points_ours": int(len(pts)), "points_naive": int(len(whole)),
        }  # fmt: skip
        print(
            f"{n} views: naive {np.median(naive):.0f} ms, ours {np.median(ours):.0f} ms", flush=True
        )
    with served(a.bundle) as (url, ready_s):
        report["ready_after_s"] = round(ready_s, 2)
        port = url.rsplit(":", 1)[1]
        triton_client = triton.InferenceServerClient(f"127.0.0.1:{port}", network_timeout=120.0)
        with httpx.Client(timeout=120) as http:
            for n, cap in captures.items():
                meta, depth = _meta(cap), _mm(cap)
                first, first_body = post_multipart(http, url, meta, depth)
                walls, labels = [], set()
                stages: dict[str, list[float]] = {}
                for _ in range(a.repeats):
                    wall, body = post_multipart(http, url, meta, depth)
                    walls.append(wall)
                    labels.add(body["label"])
                    for k, v in body["timings_ms"].items():
                        stages.setdefault(k, []).append(v)
                post_binary(triton_client, bundle.bundle_id, cap, depth)
                binary = []
                for _ in range(a.repeats):
                    wall, label = post_binary(triton_client, bundle.bundle_id, cap, depth)
                    binary.append(wall)
                    labels.add(label)
                entry = report["captures"][f"{n} views"]
                entry.update({
                    "body_mb": round(depth.nbytes / 1e6, 1),
                    "first_request_ms": round(first, 1),
                    # Where the first request's time went: the server's own stages, the rest
                    # the transport and the multipart parse (compare the p50s).
                    "first_request_server_ms": first_body["timings_ms"],
                    "multipart_client_ms": _pct(walls),
                    "binary_client_ms": _pct(binary),
                    "server_ms": {k: _pct(v) for k, v in stages.items()},
                    "labels": sorted(labels),
                })  # fmt: skip
                total = entry["server_ms"]["total"]["p50"]
                print(f"{n} views: server p50 {total} ms, multipart client p50 "
                      f"{entry['multipart_client_ms']['p50']} ms, binary client p50 "
                      f"{entry['binary_client_ms']['p50']} ms", flush=True)  # fmt: skip
        triton_client.close()
    write_report("scene_latency", report, markdown(report))


def _first_server(c: dict) -> str:
    """The first request's server total, or '?' for a report from before it was recorded."""
    first = c.get("first_request_server_ms")
    return f"{first['total']:.1f} ms" if first else "?"


def markdown(r: dict) -> str:
    lines = ["# Latency on realistic scenes, over real HTTP", "",
             f"Measured by `{r['command']}` on {r['cores']} CPU cores ({r['cpu']}), bundle "
             f"`{r['bundle']}`, {r['repeats']} requests per capture and route after one warm-up. "
             "Synthetic captures from the project's own sensor: a VGA Kinect-v1-like camera "
             "0.4 m above the gripper looking down, the floor and a wall inside the default "
             "region, a table beside the garment (`benchmarks/scene_latency.py`). The service "
             f"was ready {r.get('ready_after_s', '?')} s after start.", "",
             "| capture | body | server p50 / p90 / p99 ms | multipart client p50 / p90 / p99 | "
             "binary (OIP) client p50 / p90 / p99 | first request (its server time) | "
             "naive / ours (fusion) |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip

    def three(d: dict) -> str:
        return f"{d['p50']} / {d['p90']} / {d['p99']}"

    for name, c in r["captures"].items():
        lines.append(
            f"| {name} {c['size']} | {c['body_mb']} MB | {three(c['server_ms']['total'])} | "
            f"{three(c['multipart_client_ms'])} | {three(c['binary_client_ms'])} | "
            f"{c['first_request_ms']} ms ({_first_server(c)}) | "
            f"{c['naive_ms']} / {c['ours_ms']} ms = "
            f"**{c['naive_over_ours']}x** |"
        )
    lines += ["", "Server stage medians (ms):", "",
              "| capture | " + " | ".join(next(iter(r["captures"].values()))["server_ms"]) + " |",
              "|---|" + "---|" * len(next(iter(r["captures"].values()))["server_ms"])]  # fmt: skip
    for name, c in r["captures"].items():
        lines.append(f"| {name} | " + " | ".join(str(v["p50"]) for v in c["server_ms"].values())
                     + " |")  # fmt: skip
    lines += ["", "The naive path integrates every frame whole into the same TSDF (the room "
              "fused too), in the same process; ours segments the region below the gripper, cuts "
              "the support planes and fuses the crops.", "",
              "Segmentation and the support cut, in process, interleaved (median ms; the same "
              "crops): the planes searched for on the pooled frames first and cut in the same "
              "pass as the region test (the service's path), against segmenting every frame, "
              "then searching and cutting (the reference path, which sessions take):", "",
              "| capture | one pass | reference | ratio |", "|---|---|---|---|"]  # fmt: skip
    for name, c in r["captures"].items():
        if "segment_support_one_pass_ms" in c:
            fast, slow = c["segment_support_one_pass_ms"], c["segment_support_reference_ms"]
            lines.append(f"| {name} | {fast} | {slow} | {slow / fast:.2f}x |")
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
