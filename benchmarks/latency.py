"""Latency of POST /v1/classify on the committed sample capture, per stage, on this CPU.

    python benchmarks/latency.py [--repeats 10]

Runs the app in-process through a real HTTP client (no network), prints the per-stage medians
and writes them to reports/benchmarks.md and reports/benchmarks.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

from fastapi.testclient import TestClient

from service.api.app import create_app
from service.settings import Settings

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / "samples" / "capture"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()
    meta = (SAMPLE / "meta.json").read_text()
    depth = (SAMPLE / "depth.npz").read_bytes()
    n_frames = len(json.loads(meta)["T_world_gripper"])
    stages: dict[str, list[float]] = {}
    wall: list[float] = []
    with TestClient(create_app(Settings())) as client:
        for i in range(args.repeats + 1):
            t = time.perf_counter()
            r = client.post(
                "/v1/classify", data={"meta": meta}, files={"depth": ("depth.npz", depth)}
            )
            elapsed = (time.perf_counter() - t) * 1000
            r.raise_for_status()
            if i == 0:
                continue  # warm-up
            wall.append(elapsed)
            for k, v in r.json()["timings_ms"].items():
                stages.setdefault(k, []).append(v)
    med = {k: round(statistics.median(v), 1) for k, v in stages.items()}
    result = {
        "capture": f"samples/capture: {n_frames} frames 640x480 uint16 npz ({len(depth)} bytes)",
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "repeats": args.repeats,
        "median_stage_ms": med,
        "median_request_ms": round(statistics.median(wall), 1),
        "p90_request_ms": round(sorted(wall)[int(0.9 * (len(wall) - 1))], 1),
    }
    print(json.dumps(result, indent=1))
    out = REPO / "reports"
    out.mkdir(exist_ok=True)
    (out / "benchmarks.json").write_text(json.dumps(result, indent=1) + "\n")
    rows = "\n".join(f"| {k} | {v} |" for k, v in med.items())
    (out / "benchmarks.md").write_text(
        "# Service latency\n\n"
        f"Measured by `python benchmarks/latency.py --repeats {args.repeats}` on "
        f"{result['cores']} CPU cores, {result['capture']}.\n\n"
        f"Median request (HTTP in-process, decode to answer): **{result['median_request_ms']} ms**,"
        f" p90 {result['p90_request_ms']} ms.\n\n| stage | median ms |\n|---|---|\n{rows}\n"
    )


if __name__ == "__main__":
    main()
