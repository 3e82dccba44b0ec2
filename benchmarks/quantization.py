"""int8 dynamic quantisation of the encoder: speed, and what it does to the default recipe.

    python benchmarks/quantization.py [--repeats 200] [--shards N]

Quantises `bundles/paper/encoder.onnx` (the float32 encoder; the default bundle ships its int8
quantisation since the replicas showed no change, reports/quantization_replicas.md) with ONNX
Runtime's `quantize_dynamic` (`model_export.training.quantize`: int8 weights, activations
quantised per batch at run time) and measures:
- the time of one cloud through ONNX Runtime (2 intra-op threads, all graph optimisations) for
  both encoders, median of `--repeats`, on the network input of the sample capture;
- how far the features move (relative L2 distance, on the wide set's clouds);
- the default recipe (encoder + size + FPFH, logistic regression at the bundle's C) scored by
  leave one wide-set group out on each encoder's features (synthetic data; the replicas'
  fused clouds are not cached here).
Writes reports/quantization.json. The issue-12 rule (adopt int8 only if accuracy on the replicas
is unchanged within noise) is run by `python -m model_export.evaluation.quantization`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort

from model_export.bundles.wide import Candidate, held_out_accuracy, wide_features
from model_export.datasets.wide_set import family_groups
from model_export.evaluation.quantization import median_ms
from model_export.sensor.upload import read_wire
from model_export.training.quantize import QUANTIZED_CACHE, quantized
from service.bundle import load_bundle
from service.pipeline.flow import fuse_capture, network_input

REPO = Path(__file__).resolve().parent.parent


def cloud_ms(path: Path, points: np.ndarray, knn: np.ndarray, repeats: int) -> float:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 2
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]
    feed = dict(zip(names, (points[None], knn[None]), strict=True))
    return median_ms(lambda: session.run(None, feed), repeats, warmup=10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--shards", type=int, default=None)
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "quantization.json")
    a = ap.parse_args()
    paper = REPO / "bundles" / "paper"
    fp32 = paper / "encoder.onnx"
    int8 = quantized(fp32, REPO / QUANTIZED_CACHE)
    bundle = load_bundle(paper, threads=1)
    points = fuse_capture(read_wire(REPO / "samples" / "capture"), bundle.preprocessing)
    sampled, knn = network_input(points, bundle.preprocessing)
    speed = {name: round(cloud_ms(p, sampled, knn, a.repeats), 3)
             for name, p in (("fp32", fp32), ("int8", int8))}  # fmt: skip
    print(f"one cloud: fp32 {speed['fp32']:.2f} ms, int8 {speed['int8']:.2f} ms", flush=True)
    recipe = json.loads((REPO / "bundles" / "default" / "bundle.json").read_text())
    raw = recipe["provenance"]["classifier"]["recipe"]
    candidate = Candidate(tuple(raw["descriptors"]), str(raw["model"]), float(raw["C"]))
    wide, features_cache = REPO / "data" / "wide_set", REPO / "data" / "cache" / "wide_features"
    features, accuracy = {}, {}
    for name, path in (("fp32", fp32), ("int8", int8)):
        f, tags, _ = wide_features(wide, path, features_cache, 2, a.shards, prep_bundle=paper)
        features[name] = f
        labels = tags["label"].astype(str)
        groups = {k: g for k, g in family_groups(tags).items() if g.any() and not g.all()}
        accuracy[name] = held_out_accuracy(f, labels, groups, candidate)
    e32, e8 = features["fp32"][:, :512], features["int8"][:, :512]
    moved = np.linalg.norm(e8 - e32, axis=1) / np.maximum(np.linalg.norm(e32, axis=1), 1e-12)
    report = {
        "command": "python benchmarks/quantization.py " + " ".join(sys.argv[1:]),
        "ort": ort.__version__, "threads": 2, "graph_optimization": "ORT_ENABLE_ALL",
        "one_cloud_ms": speed, "speedup": round(speed["fp32"] / speed["int8"], 2),
        "feature_relative_l2": {"median": round(float(np.median(moved)), 4),
                                "p99": round(float(np.percentile(moved, 99)), 4)},
        "recipe": candidate.name, "clouds": int(len(moved)),
        "held_out_accuracy": {k: {g: round(v, 4) for g, v in acc.items()}
                              for k, acc in accuracy.items()},
        "mean_held_out_accuracy": {k: round(float(np.mean(list(v.values()))), 4)
                                   for k, v in accuracy.items()},
    }  # fmt: skip
    a.out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: report[k] for k in ("one_cloud_ms", "speedup", "feature_relative_l2",
                                             "mean_held_out_accuracy")}))  # fmt: skip


if __name__ == "__main__":
    main()
