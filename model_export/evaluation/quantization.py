"""The int8 encoder on the replicas: the paper's protocol, the default recipe with either encoder.

    python -m model_export.evaluation.quantization [--workers 2] [--encoder PATH]

Issue 12's rule for int8 dynamic quantisation: adopt it only if accuracy on the replicas is
unchanged within noise. This runs the default bundle's recipe (its descriptors, model, C and
draws, `study.recipe_of`) through the same leave-one-garment-out folds as
`model_export.evaluation.run`, once on the float32 encoder's features and once on its int8
quantisation's (`training.quantize`), on the same fused replica clouds (the evaluation's
cache; fused first where it lacks them). Both see the same captures in the same folds, so the
comparison is paired: an exact McNemar test on the captures that one gets right and the other
wrong. "Unchanged within noise" is fixed before the run: on every evaluation the test does not
reject at 5 % (p >= 0.05). It also times the encode stage as the service runs it (the sample
capture's draws as one batch, 2 threads).

Writes reports/quantization_replicas.json and .md. All data synthetic.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.features import parallel_features
from model_export.bundles.wide import make_model
from model_export.datasets.replicas import DATASETS
from model_export.evaluation.clouds import fuse_all
from model_export.evaluation.protocol import held_out_predictions, score_folds
from model_export.evaluation.settings import EvaluationSettings
from model_export.evaluation.study import (
    EVALUATIONS,
    recipe_of,
    recipe_preprocessing,
    selected,
)
from model_export.garments.hanging import GARMENT_CLASSES
from model_export.sensor.upload import read_wire
from model_export.training.quantize import QUANTIZED_CACHE, quantized
from service.bundle import load_bundle, sha256_file
from service.pipeline.encoder import OnnxEncoder
from service.pipeline.flow import encoder_input, fuse_capture

REPO = Path(__file__).resolve().parents[2]
ALPHA = 0.05


def mcnemar_p(a_only: int, b_only: int) -> float:
    """Exact two-sided McNemar p-value: of `a_only + b_only` discordant captures, the chance
    of a split at least this uneven if either side were equally likely."""
    n = a_only + b_only
    if n == 0:
        return 1.0
    k = min(a_only, b_only)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def paired(truth: np.ndarray, a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """Two methods' predictions of the same captures: accuracies, the discordant counts, the
    difference b - a with its paired standard error, and the McNemar p-value."""
    right_a, right_b = a == truth, b == truth
    a_only = int(np.count_nonzero(right_a & ~right_b))
    b_only = int(np.count_nonzero(right_b & ~right_a))
    n = int(len(truth))
    diff = (right_b.astype(float) - right_a.astype(float)).mean()
    se = float(np.sqrt(((right_b.astype(float) - right_a.astype(float) - diff) ** 2).sum())) / n
    return {
        "captures": n,
        "accuracy": [round(float(right_a.mean()), 4), round(float(right_b.mean()), 4)],
        "difference": round(float(diff), 4),
        "difference_se": round(se, 4),
        "right_first_only": a_only,
        "right_second_only": b_only,
        "mcnemar_p": round(mcnemar_p(a_only, b_only), 4),
    }


def compare(
    first: np.ndarray,
    second: np.ndarray,
    labels: np.ndarray,
    items: np.ndarray,
    datasets: np.ndarray,
    recipe: dict[str, Any],
) -> dict[str, Any]:
    """Every evaluation's protocol on two feature sets of the same captures, the recipe's
    model at its fixed C, compared capture by capture (`paired`), with per-class accuracies."""
    out = {}
    for name, sources in EVALUATIONS.items():
        idx = np.flatnonzero(np.isin(datasets, sources))
        y, g = labels[idx], items[idx]
        classes = tuple(c for c in GARMENT_CLASSES if c in set(y))
        runs = []
        for x in (first, second):
            truths, predictions, chosen = held_out_predictions(
                x[idx], y, g, (float(recipe["C"]),),
                lambda C: make_model(str(recipe["model"]), C),
            )  # fmt: skip
            runs.append((truths, predictions, score_folds(classes, truths, predictions, chosen)))
        truth = np.concatenate(runs[0][0])
        result = paired(truth, np.concatenate(runs[0][1]), np.concatenate(runs[1][1]))
        result["per_class"] = [{c: round(v, 4) for c, v in r[2].per_class.items()} for r in runs]
        out[name] = result
    return out


def unchanged(comparison: dict[str, Any]) -> bool:
    """The rule fixed before the run: no evaluation's McNemar test rejects at `ALPHA`."""
    return all(r["mcnemar_p"] >= ALPHA for r in comparison.values())


def median_ms(run: Callable[[], object], repeats: int, warmup: int = 5) -> float:
    """Median wall milliseconds of `run()` over `repeats` calls, after `warmup` untimed ones."""
    for _ in range(warmup):
        run()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        run()
        times.append((time.perf_counter() - t) * 1000)
    return statistics.median(times)


def encode_ms(path: Path, prep: Any, capture: Path, repeats: int) -> float:
    """Median ms of the service's encode stage on a capture: its draws as one batch, 2 threads."""
    sampled, knn = encoder_input(fuse_capture(read_wire(capture), prep), prep)
    encoder = OnnxEncoder(path, threads=2)
    return median_ms(lambda: encoder.features(sampled, knn), repeats)


def markdown(report: dict[str, Any]) -> str:
    names = report["encoders"]
    lines = [
        "# The int8 encoder on the replicas (issue 12)",
        "",
        "**All data synthetic** (the replicas of the paper's datasets, "
        "`model_export.datasets.replicas`).",
        "",
        f"Run: `{report['command']}` ({report['seconds']:.0f} s on 2 cores). The default "
        f"bundle's recipe ({report['recipe_text']}) through the paper's leave-one-garment-out "
        "folds, once on each encoder's features of the same fused clouds. The rule, fixed "
        "before the run: adopt int8 only if no evaluation's exact McNemar test (captures one "
        f"gets right and the other wrong) rejects at {ALPHA:.0%}.",
        "",
        f"| evaluation | captures | {names[0]} | {names[1]} | difference (SE) "
        f"| right with {names[0]} only | right with {names[1]} only | McNemar p |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in report["replicas"].items():
        lines.append(
            f"| {name} | {r['captures']} | {r['accuracy'][0]:.4f} | {r['accuracy'][1]:.4f} | "
            f"{r['difference']:+.4f} ({r['difference_se']:.4f}) | {r['right_first_only']} | "
            f"{r['right_second_only']} | {r['mcnemar_p']:.3f} |"
        )
    lines += ["", "Per class:", ""]
    for name, r in report["replicas"].items():
        classes = list(r["per_class"][0])
        cells = " | ".join(f"{r['per_class'][0][c]:.2f} → {r['per_class'][1][c]:.2f}"
                           for c in classes)  # fmt: skip
        lines.append(f"- {name}: " + cells.replace(" | ", ", ") + f" ({', '.join(classes)})")
    speed = report["encode_stage_ms"]
    lines += [
        "",
        f"The encode stage as the service runs it (the sample capture's "
        f"{report['draws']} draws as one batch, ONNX Runtime, 2 threads, median of "
        f"{report['repeats']}): {names[0]} {speed[names[0]]:.1f} ms, {names[1]} "
        f"{speed[names[1]]:.1f} ms ({speed[names[0]] / speed[names[1]]:.2f}x).",
        "",
        f"Features moved by int8: median relative L2 {report['feature_relative_l2']['median']}, "
        f"99th percentile {report['feature_relative_l2']['p99']}.",
        "",
        f"**Verdict: {'unchanged within noise' if report['unchanged'] else 'changed'}** on "
        "every evaluation by the rule above.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--encoder", type=Path, default=Path("bundles/paper/encoder.onnx"),
                    help="the float32 encoder (the default bundle's is its copy)")  # fmt: skip
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--out", type=Path, default=Path("reports/quantization_replicas.json"))
    ap.add_argument("--cache", type=Path, default=QUANTIZED_CACHE)
    a = ap.parse_args(argv)
    started = time.perf_counter()
    s = EvaluationSettings(workers=a.workers)
    prep = load_bundle(s.bundle_dir, threads=1).preprocessing
    recipe = recipe_of(s)
    assert recipe is not None, "EvaluationSettings names the default bundle as its recipe"
    int8 = quantized(a.encoder, a.cache)
    configs = [c for d in DATASETS for c in selected(s, d, None)]
    fused = fuse_all(configs, s.replicas_root, s.capture, prep, s.cache_root, s.workers)
    described = recipe_preprocessing(prep, recipe)
    features = {name: parallel_features(fused.clouds, path, described, a.workers)
                for name, path in (("float32", a.encoder), ("int8", int8))}  # fmt: skip
    datasets = np.array([c.dataset for c in fused.configs])
    comparison = compare(features["float32"], features["int8"], fused.labels, fused.items,
                         datasets, recipe)  # fmt: skip
    e32, e8 = features["float32"][:, :512], features["int8"][:, :512]
    moved = np.linalg.norm(e8 - e32, axis=1) / np.maximum(np.linalg.norm(e32, axis=1), 1e-12)
    sample = REPO / "samples" / "capture"
    speed = {name: round(encode_ms(path, described, sample, a.repeats), 2)
             for name, path in (("float32", a.encoder), ("int8", int8))}  # fmt: skip
    report = {
        "data": "synthetic replicas of the paper's datasets",
        "command": " ".join(["python -m model_export.evaluation.quantization",
                             *(argv or sys.argv[1:])]),
        "encoders": ["float32", "int8"],
        "float32_encoder": {"path": str(a.encoder), "sha256": sha256_file(a.encoder)},
        "int8_encoder": {"sha256": sha256_file(int8),
                         "how": "onnxruntime.quantization.quantize_dynamic, QInt8 weights"},
        "recipe": recipe,
        "recipe_text": (f"encoder{''.join('+' + d for d in recipe['descriptors'])} "
                        f"{recipe['model']} C={recipe['C']:g}, "
                        f"{recipe['test_time_samples']} draws"
                        + (" turned" if recipe["test_time_turns"] else "")),
        "rule": f"unchanged within noise: every evaluation's exact McNemar p >= {ALPHA}",
        "replicas": comparison,
        "unchanged": unchanged(comparison),
        "feature_relative_l2": {"median": round(float(np.median(moved)), 4),
                                "p99": round(float(np.percentile(moved, 99)), 4)},
        "draws": described.test_time_samples,
        "repeats": a.repeats,
        "encode_stage_ms": speed,
        "seconds": round(time.perf_counter() - started, 1),
    }  # fmt: skip
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(report, indent=1) + "\n")
    a.out.with_suffix(".md").write_text(markdown(report))
    print(markdown(report))
    return report


if __name__ == "__main__":
    main()
