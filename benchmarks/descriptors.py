"""The FPFH descriptor of a fused cloud: open3d's against the compiled one, same bits.

    python benchmarks/descriptors.py [--repeats 15]

Clouds: the committed sample capture and the scene benchmark's 36-view capture
(`benchmarks/scene_latency.py`), each fused by the service's path, then `descriptor_points`.
For each, in rounds so that a busy machine slows each alike: open3d's
`compute_fpfh_feature` (as the service called it before), the compiled `fpfh_histograms` in
one thread, and its two halves side by side on two threads; wall and process CPU time of the
histograms alone and of the whole `fpfh_descriptor`. Checks the bits are the same, prints the
medians and writes reports/descriptors.json (`--out`).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.scene_latency import scene_capture
from model_export.sensor.upload import read_wire
from service.pipeline.descriptors import (
    FpfhSettings,
    descriptor_points,
    fpfh_descriptor,
    oriented_points,
)
from service.pipeline.flow import Preprocessing, fuse_capture
from service.pipeline.fpfh import fpfh_histograms, open3d_histograms

REPO = Path(__file__).resolve().parent.parent
SETTINGS = FpfhSettings()


def timed(run: Callable[[], object]) -> tuple[float, float, object]:
    wall, cpu = time.perf_counter(), time.process_time()
    out = run()
    return (time.perf_counter() - wall) * 1000, (time.process_time() - cpu) * 1000, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "descriptors.json")
    a = ap.parse_args()
    prep = Preprocessing()
    clouds = {
        "sample capture": fuse_capture(read_wire(REPO / "samples" / "capture"), prep),
        "scene, 36 views": fuse_capture(scene_capture(36), prep),
    }
    radius, max_nn = SETTINGS.feature_radius_m, 2 * SETTINGS.max_neighbours
    result: dict = {
        "what": "FPFH histograms of a fused cloud's descriptor points (2,048, downsampled at "
        "2 cm); median over rounds, milliseconds; CPU is the process's CPU time",
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "repeats": a.repeats,
        "clouds": {},
    }
    with ThreadPoolExecutor(2) as pool:
        for name, fused in clouds.items():
            points = descriptor_points(fused)
            xyz, normals = oriented_points(points, SETTINGS)
            ways: dict[str, Callable[[], Any]] = {
                "open3d": partial(open3d_histograms, xyz, normals, radius, max_nn),
                "compiled, one thread": partial(fpfh_histograms, xyz, normals, radius, max_nn),
                "compiled, two threads": partial(
                    fpfh_histograms, xyz, normals, radius, max_nn, pool.map
                ),
                "descriptor, two threads": partial(fpfh_descriptor, points, map_parts=pool.map),
            }
            runs: dict[str, list[tuple[float, float]]] = {k: [] for k in ways}
            outputs: dict[str, Any] = {}
            for k, run in ways.items():  # warm-up: compile, fill caches
                outputs[k] = run()
            same = all(
                np.array_equal(outputs["open3d"], outputs[k]) for k in ways if "compiled" in k
            )
            for _ in range(a.repeats):
                for k, run in ways.items():
                    wall, cpu, _ = timed(run)
                    runs[k].append((wall, cpu))
            row: dict[str, Any] = {
                "fused points": int(len(fused)),
                "described points": int(len(xyz)),
                "same bits as open3d": bool(same),
            }
            for k, v in runs.items():
                row[k] = {
                    "wall_ms": round(statistics.median(w for w, _ in v), 2),
                    "cpu_ms": round(statistics.median(c for _, c in v), 2),
                }
            result["clouds"][name] = row
            print(name, json.dumps(row, indent=1), flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=1) + "\n")
    print("wrote", a.out)


if __name__ == "__main__":
    main()
