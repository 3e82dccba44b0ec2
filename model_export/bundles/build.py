"""Build a model bundle from a trained encoder checkpoint and a fused garment set.

    python -m model_export.bundles.build --checkpoint runs/pretrain/checkpoint.pt \
        --garments data/cache/garments_first.npz data/cache/garments_second.npz \
        --out bundles/default

Features come from the service's own code path: the exported ONNX encoder run by ONNX Runtime
on clouds sampled and neighboured by `service.pipeline.flow.network_input`.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from model_export.bundles.features import encoder_features
from model_export.bundles.svm import fit_svm
from model_export.bundles.write import write_bundle
from model_export.corpus.families import CLOTH_LIKE_FAMILIES
from model_export.datasets.garment_set import load_set
from model_export.garments.hanging import GARMENT_CLASSES
from model_export.training.checkpoint import load_encoder
from model_export.training.onnx_export import export_encoder
from model_export.training.train import TrainConfig, evaluate
from service.pipeline.encoder import OnnxEncoder
from service.pipeline.flow import Preprocessing


def describe_corpus(class_names: list[str], n_shapes: int) -> str:
    """What a shape corpus holds, for a bundle's provenance."""
    cloth = [c for c in class_names if c in CLOTH_LIKE_FAMILIES]
    widened = f" + {len(cloth)} cloth-like families ({', '.join(cloth)})" if cloth else ""
    return (f"procedural shape corpus (45 families x 200) + 823 CC0 base meshes in 10 groups"
            f"{widened}; {len(class_names)} classes, {n_shapes:,} shapes, seed 0 "
            "(model_export.corpus.build)")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--checkpoint", type=Path, required=True)
    ap.add_argument("--garments", type=Path, nargs="+", required=True)
    ap.add_argument("--out", type=Path, default=Path("bundles/default"))
    ap.add_argument("--bundle-id", default="default")
    ap.add_argument(
        "--corpus",
        type=Path,
        default=Path("data/corpus/corpus.npz"),
        help="shape corpus whose validation split scores the exact checkpoint exported",
    )
    args = ap.parse_args()

    prep = Preprocessing()
    net, state = load_encoder(args.checkpoint)
    with np.load(args.corpus, allow_pickle=False) as data:
        val = data["is_val"]
        n_classes = len(data["class_names"])
        corpus_text = describe_corpus([str(c) for c in data["class_names"]], len(val))
        val_accuracy, _ = evaluate(
            net,
            data["points"][val],
            data["labels"][val].astype(np.int64),
            n_classes,
            TrainConfig(),
        )
    configs, clouds = [], []
    for path in args.garments:
        more_configs, more_clouds = load_set(path)
        configs += more_configs
        clouds += more_clouds
    with tempfile.TemporaryDirectory() as tmp:
        onnx = export_encoder(net.encoder, Path(tmp) / "encoder.onnx", prep.n_points, prep.k)
        encoder = OnnxEncoder(onnx, threads=2)
        features = encoder_features(clouds, encoder, prep)
        labels = np.array([c.class_name for c in configs])
        groups = np.array([c.item_id for c in configs])
        fit = fit_svm(features, labels, groups)
        history = state.get("history", [])
        provenance = {
            "encoder": {
                "corpus": corpus_text,
                "epochs_completed": state["epoch"],
                "batches_into_current_epoch": state["batch"],
                "samples_seen": state["samples_seen"],
                "train_seconds_wall": round(state["seconds"], 1),
                "val_accuracy": val_accuracy,
                "val_accuracy_at_last_epoch_end": history[-1]["val_accuracy"] if history else None,
            },
            "classifier": {
                "data": "synthetic hanging garments (model_export.datasets.garment_set): "
                "XPBD cloth, virtual Kinect-class depth sensor, fused by the service pipeline",
                "sets": [str(p) for p in args.garments],
                "configurations": len(configs),
                "items": len(set(groups)),
                "per_class": dict(Counter(labels.tolist())),
                "grasp_modes": dict(Counter(c.grasp_mode for c in configs)),
                "C": fit.C,
                "cv_accuracy_by_C": {str(k): v for k, v in fit.cv_accuracy.items()},
                "cv": "item-grouped: leave-one-item-out up to 10 items, else 10 grouped folds",
            },
        }
        write_bundle(
            args.out, onnx, fit.estimator, prep, provenance, args.bundle_id, GARMENT_CLASSES
        )
    print(json.dumps(provenance, indent=1))


if __name__ == "__main__":
    main()
