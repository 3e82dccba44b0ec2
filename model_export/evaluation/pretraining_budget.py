"""More pretraining, judged on design families held out: the paper's frozen encoder, seen further.

    python -m model_export.evaluation.pretraining_budget --checkpoint runs/pretrain/checkpoint.pt

For the encoder of `bundles/paper` and each checkpoint given (exported to ONNX under
`runs/pretraining_budget/`), every stored wide-set cloud's feature (the service's path, ONNX
Runtime), then leave one wide-set group out (each design family with its solver, each rig;
`bundles.wide.family_groups`), as `model_export.bundles.wide` chooses the default bundle. Scored
for each encoder, all with the same logistic regressions (C = 0.03, the default bundle's):
- the encoder's feature alone (the paper's configuration with a linear model on the wide set);
- the default recipe: the feature with the size and FPFH descriptors.
Also the shape corpus's validation accuracy of each network. No foreign capture is read.
Writes reports/pretraining_budget.json and reports/pretraining_budget.md.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.wide import (
    Candidate,
    add_wide_arguments,
    held_out_accuracy,
    wide_features,
    write_study,
)
from model_export.corpus.build import CLASS_NAMES
from model_export.datasets.wide_set import family_groups

C = 0.03
# The shape corpus's classes without the cloth-like families.
ORIGINAL_CLASSES = len(CLASS_NAMES)
CORPORA = (Path("data/corpus/corpus.npz"), Path("data/corpus/corpus_cloth.npz"))
RECIPES = {"encoder alone": Candidate((), "logreg", C),
           "encoder + size + FPFH": Candidate(("size", "fpfh"), "logreg", C)}  # fmt: skip


def _export(checkpoint: Path, out: Path, corpora: list[Path]) -> dict[str, Any]:
    """The checkpoint's encoder as ONNX in `out`, and what it saw: its validation accuracy on
    the corpus of its own classes (of `corpora`), and on the shapes of the first corpus's
    classes alone (which every corpus begins with), so that networks pretrained on the
    original and on the widened corpus compare on the same shapes."""
    from model_export.training.checkpoint import load_encoder
    from model_export.training.onnx_export import export_encoder
    from model_export.training.train import TrainConfig, evaluate

    net, state = load_encoder(checkpoint)
    names = [str(c) for c in torch_class_names(checkpoint)]
    export_encoder(net.encoder, out / "encoder.onnx")
    for corpus in corpora:
        with np.load(corpus, allow_pickle=False) as data:
            if [str(c) for c in data["class_names"]] != names:
                continue
            val, labels = data["is_val"], data["labels"].astype(np.int64)
            accuracy, _ = evaluate(net, data["points"][val], labels[val], len(names),
                                   TrainConfig())  # fmt: skip
            shared = val & (labels < ORIGINAL_CLASSES)
            on_shared = accuracy
            if shared.sum() < val.sum():
                on_shared, _ = evaluate(net, data["points"][shared], labels[shared],
                                        len(names), TrainConfig())  # fmt: skip
        return {"samples_seen": int(state["samples_seen"]), "val_accuracy": round(accuracy, 4),
                "val_accuracy_original_classes": round(on_shared, 4), "classes": len(names),
                "corpus": str(corpus), "widened": state.get("widened", []),
                "checkpoint": str(checkpoint)}  # fmt: skip
    raise ValueError(f"none of {[str(c) for c in corpora]} has {checkpoint}'s classes")


def torch_class_names(checkpoint: Path) -> list[str]:
    """The class names a training checkpoint was trained on."""
    import torch

    return list(torch.load(checkpoint, weights_only=False, map_location="cpu")["class_names"])


def main(argv: list[str] | None = None) -> dict[str, Any]:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    add_wide_arguments(ap)
    ap.add_argument("--checkpoint", type=Path, action="append", default=[])
    ap.add_argument("--paper-bundle", type=Path, default=Path("bundles/paper"))
    ap.add_argument("--corpus", type=Path, action="append", default=None,
                    help="shape corpora, each checkpoint scored on the one of its classes "
                    "(default: the original and the widened corpus)")  # fmt: skip
    ap.add_argument("--work", type=Path, default=Path("runs/pretraining_budget"))
    ap.add_argument("--shards", type=int, default=None, help="the first shards only (tests)")
    ap.add_argument("--out", type=Path, default=Path("reports/pretraining_budget.json"))
    a = ap.parse_args(argv)
    started = time.perf_counter()
    manifest = json.loads((a.paper_bundle / "bundle.json").read_text())
    seen = manifest["provenance"]["encoder"]
    encoders = [(a.paper_bundle / "encoder.onnx",
                 {"samples_seen": int(seen["samples_seen"]),
                  "val_accuracy": round(float(seen["val_accuracy"]), 4),
                  "val_accuracy_original_classes": round(float(seen["val_accuracy"]), 4),
                  "classes": ORIGINAL_CLASSES,
                  "checkpoint": f"{a.paper_bundle} (the shipped encoder)"})]  # fmt: skip
    for i, checkpoint in enumerate(a.checkpoint):
        out = a.work / f"encoder-{i}"
        corpora = a.corpus or [c for c in CORPORA if c.exists()]
        encoders.append((out / "encoder.onnx", _export(checkpoint, out, corpora)))
    rows: list[dict[str, Any]] = []
    for onnx, info in encoders:
        features, tags, _ = wide_features(a.wide, onnx, a.cache, 2, a.shards,
                                          prep_bundle=a.paper_bundle)  # fmt: skip
        labels = tags["label"].astype(str)
        groups = {k: g for k, g in family_groups(tags).items() if g.any() and not g.all()}
        scores: dict[str, dict[str, Any]] = {}
        row = {**info, "captures": int(len(labels)), "recipes": scores}
        for name, candidate in RECIPES.items():
            acc = held_out_accuracy(features, labels, groups, candidate)
            mean = round(float(np.mean(list(acc.values()))), 4)
            scores[name] = {
                "mean": mean,
                "held_out": {k: round(v, 4) for k, v in acc.items()},
            }
            print(f"  {info['samples_seen']:>7,d} clouds seen  {name:24s} mean held-out "
                  f"{mean:.3f}", flush=True)  # fmt: skip
        rows.append(row)
    seconds = round(time.perf_counter() - started, 1)
    report = {"selection": "leave one wide-set group out, mean accuracy (as bundles.wide)",
              "C": C, "encoders": rows, "seconds": seconds}  # fmt: skip
    write_study(report, a.out, markdown(report))
    return report


def markdown(report: dict[str, Any]) -> str:
    rows = report["encoders"]
    groups = list(rows[0]["recipes"]["encoder alone"]["held_out"])
    lines = [
        "# More pretraining, judged on design families held out",
        "",
        "**Synthetic data, CPU budget.** Measured by `python -m model_export.evaluation."
        f"pretraining_budget` ({report['seconds']:.0f} s on 2 CPU cores). Each encoder is the "
        "same network pretrained on the shape corpus for longer (resumed from its checkpoint, "
        "`model_export.training.train`). Features of every stored wide-set cloud "
        f"({rows[0]['captures']:,} captures); logistic regressions with C = {report['C']:g} "
        "(the default bundle's), leave one wide-set group out. No foreign capture is read.",
        "",
        f"A corpus of more than {ORIGINAL_CLASSES} classes is the widened one "
        "(`model_export.corpus.build --cloth-like`: thin sheets and shells added), the run "
        "resumed on it with its head widened; its validation accuracy is given on all its "
        f"classes and on the {ORIGINAL_CLASSES} original ones alone.",
        "",
        "| clouds seen | corpus classes | corpus val. accuracy (original classes) "
        "| encoder alone | encoder + size + FPFH |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        classes = r.get("classes", ORIGINAL_CLASSES)
        widened = "".join(f", widened at {w['samples_seen']:,}" for w in r.get("widened", []))
        original = r.get("val_accuracy_original_classes", r["val_accuracy"])
        lines.append(f"| {r['samples_seen']:,} | {classes}{widened} | {r['val_accuracy']:.3f} "
                     f"({original:.3f}) | "
                     f"{r['recipes']['encoder alone']['mean']:.3f} | "
                     f"{r['recipes']['encoder + size + FPFH']['mean']:.3f} |")  # fmt: skip
    lines += ["", "Per held-out group (encoder alone / encoder + size + FPFH):", "",
              "| group | " + " | ".join(f"{r['samples_seen']:,}" for r in rows) + " |",
              "|---|" + "---|" * len(rows)]  # fmt: skip
    for g in groups:
        cells = [" / ".join(f"{r['recipes'][n]['held_out'][g]:.3f}" for n in RECIPES) for r in rows]
        lines.append(f"| {g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
