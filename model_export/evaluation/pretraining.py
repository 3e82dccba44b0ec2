"""Report what pretraining is worth: the training curve, validation accuracy, and linear-SVM
accuracy on synthetic garments with pretrained, random and garments-only features.

    python -m model_export.evaluation.pretraining --pretrained runs/pretrain/checkpoint.pt \
        --garments-only runs/garments_only/checkpoint.pt --eval data/cache/garments_first.npz

Writes reports/pretraining.json, reports/pretraining.md and reports/figures/training_curve.png.
All three feature extractors run through the service's own path (ONNX Runtime on clouds
sampled and neighboured by service.pipeline.flow) and are scored with the paper's
leave-one-garment-out protocol on the same fused captures.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from model_export.bundles.features import encoder_features
from model_export.datasets.garment_set import load_set
from model_export.evaluation.protocol import ProtocolResult, leave_one_garment_out
from model_export.garments.hanging import GARMENT_CLASSES
from model_export.training.checkpoint import load_encoder
from model_export.training.network import Encoder, KnnNet, NetworkConfig
from model_export.training.onnx_export import export_encoder
from model_export.training.train import TrainConfig, evaluate
from service.pipeline.encoder import OnnxEncoder
from service.pipeline.flow import Preprocessing

REPORTS = Path("reports")


def garment_accuracy(encoder: Encoder, clouds: list[np.ndarray], labels, items) -> ProtocolResult:
    """Leave-one-garment-out linear-SVM accuracy of one encoder's features."""
    prep = Preprocessing()
    with tempfile.TemporaryDirectory() as tmp:
        onnx = export_encoder(encoder, Path(tmp) / "encoder.onnx", prep.n_points, prep.k)
        features = encoder_features(clouds, OnnxEncoder(onnx, threads=2), prep)
    return leave_one_garment_out(features, labels, items, GARMENT_CLASSES)


def training_curve(history: list[dict], out: Path, title: str) -> None:
    seen = [h["samples_seen"] for h in history]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(seen, [h["train_loss"] for h in history], "o-")
    ax[0].set(xlabel="training clouds seen", ylabel="mean train NLL loss", title="loss")
    ax[1].plot(seen, [h["val_accuracy"] for h in history], "o-", color="C1")
    ax[1].set(xlabel="training clouds seen", ylabel="val accuracy", title="validation", ylim=(0, 1))
    fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pretrained", type=Path, required=True)
    ap.add_argument("--garments-only", type=Path, required=True)
    ap.add_argument("--eval", type=Path, nargs="+", required=True)
    ap.add_argument("--corpus", type=Path, default=Path("data/corpus/corpus.npz"))
    args = ap.parse_args()
    torch.set_num_threads(2)

    net, state = load_encoder(args.pretrained)
    with np.load(args.corpus, allow_pickle=False) as data:
        val = data["is_val"]
        va_x, va_y = data["points"][val], data["labels"][val].astype(np.int64)
        class_names = [str(c) for c in data["class_names"]]
    val_acc, per_class = evaluate(net, va_x, va_y, len(class_names), TrainConfig())

    configs, clouds = [], []
    for path in args.eval:
        more_configs, more_clouds = load_set(path)
        configs += more_configs
        clouds += more_clouds
    labels = np.array([c.class_name for c in configs])
    items = np.array([c.item_id for c in configs])
    g_net, g_state = load_encoder(args.garments_only)
    torch.manual_seed(0)
    random_net = KnnNet(NetworkConfig(n_classes=len(class_names))).eval()
    results = {
        "pretrained": garment_accuracy(net.encoder, clouds, labels, items),
        "random_init": garment_accuracy(random_net.encoder, clouds, labels, items),
        "garments_only": garment_accuracy(g_net.encoder, clouds, labels, items),
    }
    corpus = json.loads((REPORTS / "corpus.json").read_text())
    summary = {
        "families": corpus["n_procedural_families"],
        "base_mesh_groups": corpus["n_base_mesh_groups"],
        "classes": corpus["n_classes"],
        "train_shapes": corpus["n_train"],
        "val_shapes": corpus["n_val"],
        "checkpoint": str(args.pretrained),
        "samples_seen": state["samples_seen"],
        "epochs_completed": state["epoch"],
        "train_seconds": round(state["seconds"], 1),
        "val_accuracy": val_acc,
        "val_accuracy_per_class": dict(zip(class_names, per_class, strict=True)),
        "garment_svm_accuracy": {k: r.overall for k, r in results.items()},
        "garment_svm_per_class": {k: r.per_class for k, r in results.items()},
        "garment_eval_set": {
            "paths": [str(p) for p in args.eval],
            "configurations": len(configs),
            "items": len(set(items)),
            "protocol": "leave one garment per class out; C by inner leave-one-out",
        },
        "garments_only_run": {
            "samples_seen": g_state["samples_seen"],
            "epochs_completed": g_state["epoch"],
            "train_seconds": round(g_state["seconds"], 1),
        },
    }
    (REPORTS / "pretraining.json").write_text(json.dumps(summary, indent=1) + "\n")
    training_curve(
        state["history"],
        REPORTS / "figures" / "training_curve.png",
        f"pretraining on the shape corpus ({state['samples_seen']} clouds, CPU)",
    )
    (REPORTS / "pretraining.md").write_text(markdown(summary))
    print(json.dumps(summary["garment_svm_accuracy"], indent=1), val_acc)


def markdown(s: dict) -> str:
    """The human report beside reports/pretraining.json."""
    acc = s["garment_svm_accuracy"]
    per = s["garment_svm_per_class"]
    rows = "\n".join(
        f"| {name} | {acc[key]:.3f} | "
        + " | ".join(f"{per[key][c]:.2f}" for c in GARMENT_CLASSES)
        + " |"
        for key, name in (
            ("pretrained", "pretrained on the shape corpus (ours)"),
            ("random_init", "same network, random weights"),
            ("garments_only", "same network, pretrained on garment meshes only"),
        )
    )
    val_rows = "\n".join(
        f"| {c} | {a:.2f} |" for c, a in sorted(s["val_accuracy_per_class"].items())
    )
    ev = s["garment_eval_set"]
    g = s["garments_only_run"]
    return f"""# Pretraining the k-NN network on our shape corpus

**Synthetic data, CPU budget.** The corpus is ours: {s["families"]} procedural shape families
and {s["base_mesh_groups"]} groups of real CC0 meshes, {s["classes"]} classes,
{s["train_shapes"]} training and {s["val_shapes"]} validation shapes of 2,048 points (the
paper used ShapeNet: 55 classes, >42k meshes). Training follows the paper (Adam, lr 1e-3,
betas 0.9/0.999, batch 32, cross-entropy, a fresh random 1,024 of the 2,048 points and a random
rotation about the vertical axis every epoch) with the service's own sampling, normalisation
and k-NN code, on 2 CPU cores shared with other jobs: **{s["samples_seen"]:,} training clouds
seen ({s["epochs_completed"]} full epochs, {s["train_seconds"] / 60:.0f} min)**, against the
paper's 100 epochs on a GPU. Validation accuracy of the exported checkpoint:
**{s["val_accuracy"]:.3f}** (paper, on ShapeNet: 0.75). This report describes the training
checkpoint `{s.get("checkpoint", "?")}`; a bundle's encoder is the one its `bundle.json` names
(`provenance.encoder.samples_seen`), which may be an earlier point of the same run.

![training curve](figures/training_curve.png)

## Does pretraining help? Linear SVM on synthetic hanging garments

{ev["configurations"]} fused captures of {ev["items"]} unique synthetic garments (random,
lowest and unfolding grasps; `{", ".join(ev["paths"])}`), features from the service path
(ONNX Runtime), the paper's protocol: one garment per class held out per iteration, C chosen by
leave-one-garment-out inside the training items, accuracies averaged over iterations.

| features | overall | {" | ".join(GARMENT_CLASSES)} |
|---|---|{"---|" * len(GARMENT_CLASSES)}
{rows}

The garments-only network is the same architecture trained by the same script on 2,048-point
surface samples of the 1,838 replica garment meshes (items disjoint from the evaluation
garments), {g["samples_seen"]:,} clouds seen ({g["train_seconds"] / 60:.0f} min, 1 core).
These are the numbers as measured; with {ev["items"]} garments the spread between rows is
within a few configurations' worth of noise, so read them as a first indication only.

## Validation accuracy per corpus class

| class | accuracy |
|---|---|
{val_rows}

Reproduce: `python -m model_export.evaluation.pretraining --pretrained runs/pretrain/checkpoint.pt
--garments-only runs/garments_only/checkpoint.pt --eval data/cache/garments_first.npz
data/cache/garments_second.npz` (after the runs in the README).
"""


if __name__ == "__main__":
    main()
