"""Regenerate the whole evaluation from the replicas in one command.

    python -m model_export.evaluation.run [--limit-items N] [--configs-per-item M]
        [--views-stride S] [--reduced] [--hang-missing] [--workers 2]

Renders and fuses every (selected) replica configuration (cached under data/cache/fused/),
computes ours and the baselines under the paper's protocol, the calibration and the sensor
transfer, and writes reports/evaluation.json, reports/evaluation.md and reports/figures/. The
full run then rewrites the default bundle: the same encoder, its SVM fitted on every replica
capture and the extra garment sets, the evaluation's summary in bundle.json
(`model_export.evaluation.default_bundle`).
``--reduced`` is the CI mode: 3 items per class, 1 configuration each, every 4th view at
160x120, a short CNN schedule, no bundle written unless --bundle-out is given.
``--hang-missing`` hangs the selected configurations the store lacks (through
`model_export.datasets.store`) instead of leaving them out.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from model_export.evaluation.clouds import CaptureSettings
from model_export.evaluation.settings import EvaluationSettings, reduced_settings


def _sensor(text: str, views_stride: int) -> CaptureSettings:
    """'1.2:640x480' -> the capture settings of a camera at 1.2 m with 640x480 pixels."""
    distance, size = text.split(":")
    width, height = (int(v) for v in size.lower().split("x"))
    return CaptureSettings(views_stride=views_stride, width_px=width, height_px=height,
                           distance_m=float(distance))  # fmt: skip


def parse_settings(argv: list[str]) -> EvaluationSettings:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--reduced", action="store_true", help="the fast CI mode")
    ap.add_argument("--limit-items", type=int, help="items per class (default: all)")
    ap.add_argument("--configs-per-item", type=int, help="configurations per item (default: all)")
    ap.add_argument("--views-stride", type=int, help="keep every S-th view (default 1)")
    ap.add_argument("--resolution", help="WxH pixels of the main evaluation (default 640x480)")
    ap.add_argument("--cnn-epochs", type=int)
    ap.add_argument("--cnn-train-views-stride", type=int, help="CNN trains on every S-th view")
    ap.add_argument("--transfer-dataset", choices=("random_grasp", "lowest_point"))
    ap.add_argument("--transfer-configs-per-item", type=int)
    ap.add_argument("--transfer-source", help="DISTANCE_M:WxH, default 1.2:640x480")
    ap.add_argument("--transfer-target", help="DISTANCE_M:WxH, default 2.4:320x240")
    ap.add_argument("--hang-missing", action="store_true")
    ap.add_argument("--replicas", type=Path)
    ap.add_argument("--cache", type=Path)
    ap.add_argument("--reports", type=Path)
    ap.add_argument("--bundle", type=Path, help="the bundle whose encoder is evaluated")
    ap.add_argument(
        "--bundle-out", type=Path, help="write the evaluated bundle here (full run: --bundle)"
    )
    ap.add_argument(
        "--extra-sets", type=Path, nargs="*", help="fused garment sets the bundle's SVM adds"
    )
    ap.add_argument("--workers", type=int)
    ap.add_argument("--seed", type=int)
    a = ap.parse_args(argv)
    s = reduced_settings() if a.reduced else EvaluationSettings()
    capture = s.capture
    if a.views_stride is not None:
        capture = replace(capture, views_stride=a.views_stride)
    if a.resolution is not None:
        w, h = (int(v) for v in a.resolution.lower().split("x"))
        capture = replace(capture, width_px=w, height_px=h)
    cnn = s.depth_cnn
    if a.cnn_epochs is not None:
        cnn = replace(cnn, epochs=a.cnn_epochs)
    if a.cnn_train_views_stride is not None:
        cnn = replace(cnn, train_views_stride=a.cnn_train_views_stride)
    seed = s.seed if a.seed is None else a.seed
    overrides = {
        "items_per_class": a.limit_items,
        "configs_per_item": a.configs_per_item,
        "transfer_dataset": a.transfer_dataset,
        "transfer_configs_per_item": a.transfer_configs_per_item,
        "replicas_root": a.replicas,
        "cache_root": a.cache,
        "reports_dir": a.reports,
        "bundle_dir": a.bundle,
        "bundle_out": a.bundle_out,
        "extra_sets": None if a.extra_sets is None else tuple(a.extra_sets),
        "workers": a.workers,
    }
    s = replace(s, **{k: v for k, v in overrides.items() if v is not None})
    if a.bundle is not None and a.bundle_out is None and s.bundle_out is not None:
        s = replace(s, bundle_out=a.bundle)  # the full run rewrites the bundle it evaluated
    source = s.transfer_source if a.transfer_source is None else _sensor(a.transfer_source, 1)
    target = s.transfer_target if a.transfer_target is None else _sensor(a.transfer_target, 1)
    stride = capture.views_stride
    return replace(
        s,
        capture=capture,
        depth_cnn=replace(cnn, seed=seed),
        seed=seed,
        hang_missing=a.hang_missing or s.hang_missing,
        transfer_source=replace(source, views_stride=stride),
        transfer_target=replace(target, views_stride=stride),
    )


def main(argv: list[str] | None = None) -> dict:
    """Run the evaluation; returns the report written to reports/evaluation.json."""
    argv = sys.argv[1:] if argv is None else argv
    # One process per core: the renderer, open3d and torch must not spawn threads of their own.
    for var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from model_export.evaluation.study import evaluate

    settings = parse_settings(argv)
    started = time.perf_counter()
    report = evaluate(settings, command=" ".join(["python -m model_export.evaluation.run", *argv]))
    compute = report["compute"]
    print(f"evaluation done in {time.perf_counter() - started:.0f} s -> {settings.reports_dir}")
    for dataset in ("random_grasp", "lowest_point", "mixed"):
        scores = ", ".join(f"{k} {v['overall']:.2f}" for k, v in report[dataset].items())
        print(f"  {dataset}: {scores}")
    print(f"  measured per configuration: {compute['per_config_s']}")
    print(f"  full-run estimate at {compute['full_settings']}: {compute['full_run_estimate']}")
    return report


if __name__ == "__main__":
    main()
