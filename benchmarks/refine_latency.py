"""What pose refinement costs a request: the fusion stages with and without it, in-process.

    python benchmarks/refine_latency.py --repeats 5

On the committed sample (36 views) and the realistic scene of `benchmarks/scene_latency.py`
(36 VGA views, floor, wall and table in view), the median milliseconds of each stage of
`fuse_capture` with `refine=None`, with the service's `RefineSettings()` and with the
refinement it replaced (voxel thinning, F from every view), the three in turn; writes
`reports/refine_latency.json`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.scene_latency import scene_capture  # noqa: E402
from model_export.sensor.upload import read_wire  # noqa: E402
from service.pipeline.flow import Preprocessing, Timings, fuse_capture  # noqa: E402
from service.pipeline.refine import RefineSettings  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    prep = Preprocessing()
    report: dict = {"command": "python benchmarks/refine_latency.py " + " ".join(sys.argv[1:]),
                    "cores": os.cpu_count(), "stages_ms_p50": {}}  # fmt: skip
    captures = {"sample (36 views)": read_wire(REPO / "samples" / "capture"),
                "scene (36 VGA views, floor, wall, table)": scene_capture(36)}  # fmt: skip
    variants = {
        "plain": None,
        "refined": RefineSettings(),
        # the service's refinement before (reports/refine_selection.md), for the ratio
        "refined, voxel thinning, F from every view (before)": RefineSettings(
            thinning="voxel", normal_neighbours=10, fit_source_stride=1
        ),
    }
    for name, capture in captures.items():
        runs: dict[str, list[dict[str, float]]] = {label: [] for label in variants}
        for _ in range(a.repeats):  # the variants in turn, so that a busy machine slows each alike
            for label, refine in variants.items():
                t = Timings()
                fuse_capture(capture, prep, timings=t, refine=refine)
                runs[label].append(t.ms)
        for label, got in runs.items():
            stages = {k: round(float(np.median([r[k] for r in got])), 1) for k in got[0]}
            report["stages_ms_p50"][f"{name}, {label}"] = stages
            print(f"{name}, {label}: {stages}", flush=True)
    (REPO / "reports" / "refine_latency.json").write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
