"""Does more synthetic data help on families the model never saw? A learning curve.

    python -m model_export.evaluation.data_scaling [--bundle bundles/default] [--fitted-below N]

The default bundle's recipe (its descriptors, model and C from bundle.json) is fitted on its
own features (the encoder as the bundle serves it, int8 and over its draws of the cloud) of a
growing share of the wide training set's items (the same nested subsets for every held-out
group: 10 %, 25 %, 50 %, 75 %, 100 % of every stored item), leaving one design family or rig
out each time, and scored on the whole held-out group. With `--fitted-below N`, one more
column: the configurations with an index below N (the data a bundle was fitted on), against
the same held-out captures. Writes reports/data_scaling.{json,md} and figures/data_scaling.png.
The foreign meshes take no part.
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
    fit_model,
    make_model,
    served_features,
)
from model_export.datasets.wide_set import family_groups
from service.bundle import load_bundle

SHARES = (0.1, 0.25, 0.5, 0.75, 1.0)


def curve(features: np.ndarray, tags: dict[str, np.ndarray], recipe: Candidate,
          seed: int = 0, fitted_below: int | None = None) -> dict[str, Any]:  # fmt: skip
    """Held-out accuracy per group and share of the training items (and, given `fitted_below`,
    of the configurations with an index below it, as "below N")."""
    labels = tags["label"].astype(str)
    items = tags["item"].astype(str)
    order = np.random.default_rng(seed).permutation(np.unique(items))
    rank = {item: r / len(order) for r, item in enumerate(order)}
    item_rank = np.array([rank[i] for i in items])
    x = features[:, columns(recipe.descriptors)]
    index = tags["index"].astype(np.int64)
    subsets = {f"{share:g}": item_rank < share for share in SHARES}
    if fitted_below is not None:
        subsets[f"below {fitted_below}"] = index < fitted_below
    out: dict[str, Any] = {}
    for name, held in family_groups(tags).items():
        out[name] = {}
        for key, subset in subsets.items():
            train = ~held & subset
            model = fit_model(make_model(recipe.model, recipe.C), x[train], labels[train])
            acc = float((model.predict(x[held]) == labels[held]).mean())
            n = int(train.sum())
            out[name][key] = {"accuracy": round(acc, 4), "configurations": n}
    return out


def plot(result: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, by_share in result.items():
        shares = [v for k, v in by_share.items() if not k.startswith("below")]
        xs = [v["configurations"] for v in shares]
        line = ax.plot(xs, [v["accuracy"] for v in shares], "o-", label=f"held out: {name}")
        for k, v in by_share.items():
            if k.startswith("below"):  # a bundle's own data: a hollow marker on its curve
                ax.plot(v["configurations"], v["accuracy"], "s", mfc="none",
                        color=line[0].get_color())  # fmt: skip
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
    ap.add_argument("--fitted-below", type=int, default=None, metavar="N",
                    help="one more column: the configurations with an index below N")  # fmt: skip
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    bundle = load_bundle(a.bundle, threads=1)
    provenance = bundle.manifest["provenance"]
    raw = provenance["classifier"]["recipe"]
    recipe = Candidate(tuple(raw["descriptors"]), str(raw["model"]), float(raw["C"]))
    # The encoder's float32 file (a quantised bundle names the bundle it came from) and how the
    # bundle draws the cloud: the features the bundle itself computes.
    encoder = provenance["encoder"]
    source = Path(encoder.get("from_bundle", a.bundle))
    prep = bundle.preprocessing
    features, tags, _, served = served_features(
        a.wide, source / "encoder.onnx", a.cache, a.workers, prep.test_time_samples,
        prep.test_time_turns, "quantized" in encoder, a.shards,
    )  # fmt: skip
    result = curve(features, tags, recipe, fitted_below=a.fitted_below)
    a.reports.mkdir(parents=True, exist_ok=True)
    draws = f"{prep.test_time_samples} draw(s){' turned' if prep.test_time_turns else ''}"
    kind = "int8" if "quantized" in encoder else "float32"
    what = " + ".join([f"encoder ({kind}, {draws} of the cloud)", *recipe.descriptors])
    report = {"recipe": raw, "features": what, "shares": list(SHARES),
              "fitted_below": a.fitted_below, "configurations": len(tags["index"]),
              "held_out": result, "command": "python -m model_export.evaluation.data_scaling"
              + (f" --fitted-below {a.fitted_below}" if a.fitted_below else "")}  # fmt: skip
    (a.reports / "data_scaling.json").write_text(json.dumps(report, indent=1) + "\n")
    plot(result, a.reports / "figures" / "data_scaling.png")
    heads = [f"{s:.0%} of items" for s in SHARES]
    if a.fitted_below is not None:
        heads.append(f"index below {a.fitted_below:,}")
    lines = ["# More synthetic data, on families never seen", "",
             f"All data synthetic (the wide training set, {len(tags['index']):,} stored "
             f"configurations). Run: `{report['command']}`. The default recipe "
             f"({recipe.name}) fitted on a share of the wide set's items, one family or rig held "
             f"out each time, scored on the whole held-out group. Features: {report['features']}.",
             "", "| held out | " + " | ".join(heads) + " |",
             "|---|" + "---|" * len(heads)]  # fmt: skip
    for name, by_share in result.items():
        cells = [f"{v['accuracy']:.3f} ({v['configurations']})" for v in by_share.values()]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    means = [float(np.mean([by[k]["accuracy"] for by in result.values()]))
             for k in next(iter(result.values()))]  # fmt: skip
    lines.append("| **mean over the groups** | " + " | ".join(f"**{m:.4f}**" for m in means) + " |")
    lines += ["", "Accuracy (training configurations).", "",
              "![data scaling](figures/data_scaling.png)", ""]  # fmt: skip
    (a.reports / "data_scaling.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return report


if __name__ == "__main__":
    main()
