"""The classify stage alone: each bundle's classifier on the committed sample's feature.

    python benchmarks/classifier_stage.py NAME=FOLDER [NAME=FOLDER ...] [--calls 2000]

The sample capture is fused and its feature computed once per bundle (the service's path,
`fuse_capture` then `cloud_feature`), then each bundle's `classifier.probabilities` is called on
that one row, `--calls` times, the bundles in turn in rounds of 100 calls so that a busy machine
slows each alike. Prints the median and p90 per call and writes reports/classifier_stage.json
(`--out`). This is the `classify` stage of `timings_ms`: an ensemble's extra members show here.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from model_export.sensor.upload import read_wire
from service.bundle import load_bundle
from service.pipeline.flow import cloud_feature, fuse_capture

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / "samples" / "capture"
ROUND = 100


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("bundles", nargs="+", metavar="NAME=FOLDER")
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "classifier_stage.json")
    a = ap.parse_args()
    capture = read_wire(SAMPLE)
    loaded = {}
    for spec in a.bundles:
        name, _, folder = spec.partition("=")
        bundle = load_bundle(Path(folder), threads=1)
        points = fuse_capture(capture, bundle.preprocessing)
        feature = cloud_feature(points, bundle.encoder, bundle.preprocessing)[None]
        loaded[name] = (bundle, feature, folder)
    times: dict[str, list[float]] = {name: [] for name in loaded}
    for _ in range(max(1, a.calls // ROUND)):
        for name, (bundle, feature, _) in loaded.items():
            for _ in range(ROUND):
                t = time.perf_counter()
                bundle.classifier.probabilities(feature)
                times[name].append((time.perf_counter() - t) * 1000)
    result = {
        "what": "classifier.probabilities on the sample capture's feature, one row a call",
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "calls": len(next(iter(times.values()))),
        "bundles": {
            name: {
                "folder": folder,
                "estimator": type(bundle.classifier.estimator).__name__,
                "feature_dim": int(feature.shape[1]),
                "median_ms": round(statistics.median(times[name]), 3),
                "p90_ms": round(float(np.percentile(times[name], 90)), 3),
            }
            for name, (bundle, feature, folder) in loaded.items()
        },
    }
    print(json.dumps(result, indent=1))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
