"""Does more synthetic data help on families the model never saw? A learning curve.

    python -m model_export.evaluation.data_scaling [--bundle bundles/default]

The default bundle's recipe (its descriptors, model and C from bundle.json) is fitted on a
growing share of the wide training set's items (the same nested subsets for every held-out
group: 10 %, 25 %, 50 %, 100 %), leaving one design family or rig out each time, and scored on
the held-out group. Writes reports/data_scaling.{json,md} and figures/data_scaling.png. The
foreign meshes take no part.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.wide import (
    Candidate,
    add_wide_arguments,
    columns,
    make_model,
    wide_features,
)
from model_export.datasets.wide_set import family_groups
from service.bundle import load_bundle

SHARES = (0.1, 0.25, 0.5, 1.0)


def curve(features: np.ndarray, tags: dict[str, np.ndarray], recipe: Candidate,
          seed: int = 0) -> dict[str, Any]:  # fmt: skip
    """Held-out accuracy per group and share of the training items."""
    labels = tags["label"].astype(str)
    items = tags["item"].astype(str)
    order = np.random.default_rng(seed).permutation(np.unique(items))
    rank = {item: r / len(order) for r, item in enumerate(order)}
    item_rank = np.array([rank[i] for i in items])
    x = features[:, columns(recipe.descriptors)]
    out: dict[str, Any] = {}
    for name, held in family_groups(tags).items():
        out[name] = {}
        for share in SHARES:
            train = ~held & (item_rank < share)
            model = make_model(recipe.model, recipe.C).fit(x[train], labels[train])
            acc = float((model.predict(x[held]) == labels[held]).mean())
            n = int(train.sum())
            out[name][f"{share:g}"] = {"accuracy": round(acc, 4), "configurations": n}
    return out


def plot(result: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, by_share in result.items():
        xs = [v["configurations"] for v in by_share.values()]
        ax.plot(xs, [v["accuracy"] for v in by_share.values()], "o-", label=f"held out: {name}")
    ax.set(xscale="log", xlabel="training configurations (log)", ylabel="held-out accuracy",
           title="Default recipe: accuracy on a family it never saw, by data")  # fmt: skip
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--bundle", type=Path, default=Path("bundles/default"))
    add_wide_arguments(ap)
    ap.add_argument("--reports", type=Path, default=Path("reports"))
    ap.add_argument("--shards", type=int, default=None, help="the first shards only (tests)")
    a = ap.parse_args(argv)
    raw = load_bundle(a.bundle, threads=1).manifest["provenance"]["classifier"]["recipe"]
    recipe = Candidate(tuple(raw["descriptors"]), str(raw["model"]), float(raw["C"]))
    features, tags, _ = wide_features(a.wide, a.bundle / "encoder.onnx", a.cache, 2, a.shards)
    result = curve(features, tags, recipe)
    a.reports.mkdir(parents=True, exist_ok=True)
    report = {"recipe": raw, "shares": list(SHARES), "held_out": result,
              "command": "python -m model_export.evaluation.data_scaling"}  # fmt: skip
    (a.reports / "data_scaling.json").write_text(json.dumps(report, indent=1) + "\n")
    plot(result, a.reports / "figures" / "data_scaling.png")
    lines = ["# More synthetic data, on families never seen", "",
             "All data synthetic (the wide training set). The default recipe fitted on a share of "
             "the wide set's items, one family or rig held out each time.", "",
             "| held out | " + " | ".join(f"{s:.0%} of items" for s in SHARES) + " |",
             "|---|" + "---|" * len(SHARES)]  # fmt: skip
    for name, by_share in result.items():
        cells = [f"{v['accuracy']:.3f} ({v['configurations']})" for v in by_share.values()]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "Accuracy (training configurations).", "",
              "![data scaling](figures/data_scaling.png)", ""]  # fmt: skip
    (a.reports / "data_scaling.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return report


if __name__ == "__main__":
    main()
