"""What fine-tuning the encoder does on a garment family it never saw, measured honestly.

    python -m model_export.evaluation.finetune_effect --encoder runs/ft_hold_rest/encoder.onnx \
        --hold-out "family rest_shape/xpbd" [--history runs/ft_hold_rest/history.json]

The fine-tuned encoder (`model_export.training.finetune --hold-out GROUP`) never saw GROUP, so
only that group is an honest test of it. For both encoders, the shipped one frozen and the
fine-tuned one, the default bundle's recipe (a logistic regression on the encoder's feature
with none, the size, or the size and FPFH descriptors, at two C) is fitted on every other
wide-set capture and scored on GROUP. Writes reports/finetune.json and reports/finetune.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.wide import add_wide_arguments, columns, make_model, wide_features
from model_export.datasets.wide_set import family_groups

DESCRIPTOR_SETS: tuple[tuple[str, ...], ...] = ((), ("size",), ("size", "fpfh"))
C_VALUES = (0.003, 0.03)


def held_out_table(features: np.ndarray, tags: dict[str, np.ndarray],
                   group: str) -> list[dict[str, Any]]:  # fmt: skip
    """Accuracy on `group` of the recipe fitted on the rest, per descriptor set and C."""
    labels = tags["label"].astype(str)
    held = family_groups(tags)[group]
    rows = []
    for descriptors in DESCRIPTOR_SETS:
        x = features[:, columns(descriptors)]
        for c in C_VALUES:
            model = make_model("logreg", c).fit(x[~held], labels[~held])
            accuracy = float((model.predict(x[held]) == labels[held]).mean())
            rows.append({"descriptors": list(descriptors), "C": c, "accuracy": round(accuracy, 4)})
    return rows


def main(argv: list[str] | None = None) -> dict[str, Any]:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--encoder", type=Path, required=True, help="the fine-tuned encoder.onnx")
    ap.add_argument("--hold-out", required=True, help="the group the fine-tuning never saw")
    ap.add_argument("--history", type=Path, help="the fine-tuning's history.json")
    ap.add_argument("--base-bundle", type=Path, default=Path("bundles/paper"))
    add_wide_arguments(ap)
    ap.add_argument("--shards", type=int, default=None, help="the first shards only (tests)")
    ap.add_argument("--reports", type=Path, default=Path("reports"))
    a = ap.parse_args(argv)
    report: dict[str, Any] = {"held_out_group": a.hold_out, "encoders": {}}
    for name, path in (("frozen", a.base_bundle / "encoder.onnx"), ("fine-tuned", a.encoder)):
        features, tags, _ = wide_features(a.wide, path, a.cache, 2, a.shards,
                                          prep_bundle=a.base_bundle)  # fmt: skip
        report["encoders"][name] = held_out_table(features, tags, a.hold_out)
    report["held_out_captures"] = int(family_groups(tags)[a.hold_out].sum())
    if a.history and a.history.exists():
        state = json.loads(a.history.read_text())["state"]
        report["finetune"] = {k: state[k] for k in ("epoch", "samples_seen", "seconds")}
        report["finetune"]["history"] = state["history"]
    args = sys.argv[1:] if argv is None else argv
    report["command"] = "python -m model_export.evaluation.finetune_effect " + " ".join(args)
    a.reports.mkdir(parents=True, exist_ok=True)
    (a.reports / "finetune.json").write_text(json.dumps(report, indent=1) + "\n")
    (a.reports / "finetune.md").write_text(markdown(report))
    for name, rows in report["encoders"].items():
        print(name, [(r["descriptors"], r["C"], r["accuracy"]) for r in rows])
    return report


def markdown(r: dict[str, Any]) -> str:
    n = r["held_out_captures"]
    lines = ["# Fine-tuning the encoder: the effect on a family it never saw", "",
             f"Measured by `{r['command']}` (synthetic wide set; 2 CPU cores). The fine-tuned "
             f"encoder never saw `{r['held_out_group']}` ({n} captures; one standard error of "
             f"an accuracy near 0.6 is {np.sqrt(0.24 / n):.3f}). Logistic regressions of the "
             "default recipe, fitted on every other wide-set capture, scored on it.",
             ""]  # fmt: skip
    if "finetune" in r:
        f = r["finetune"]
        lines += [f"Fine-tuning: {f['epoch']} epochs, {f['samples_seen']:,} clouds seen, "
                  f"{f['seconds'] / 60:.1f} min. Its own head on the held-out family after each "
                  "epoch: " + ", ".join(f"{h['held_out_accuracy']:.3f}" for h in f["history"])
                  + ".", ""]  # fmt: skip
    lines += ["| descriptors | C | frozen | fine-tuned | difference |", "|---|---|---|---|---|"]
    for a, b in zip(r["encoders"]["frozen"], r["encoders"]["fine-tuned"], strict=True):
        d = " + ".join(a["descriptors"]) or "none"
        lines.append(f"| {d} | {a['C']:g} | {a['accuracy']:.3f} | {b['accuracy']:.3f} | "
                     f"{b['accuracy'] - a['accuracy']:+.3f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
