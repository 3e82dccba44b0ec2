"""More design families, or more garments of the same ones: what a family never seen gains.

    python -m model_export.evaluation.family_diversity [--shards N]

More captures of the wide set's own families gain less and less on a family held out
(reports/data_scaling.md: +4.7 points from 10 to 100 % of the items, +0.4 from 75 to 100 %).
Whether a new design family would gain more is the question that decides what to synthesise
next. Here, with the same number of training captures, each design family (with its solver) of
the wide set held out in turn and the default recipe (the seed ensemble on encoder + size +
FPFH) fitted on:

- `n` captures of one family of a pair of the other families alone (each in turn, the two
  accuracies averaged);
- `n` captures of both, half from each;

for every pair of the other families (one pair while the wide set had three families, three
since the sketches joined), where `n` is the smaller of the pair's sizes, the rows drawn at
random (seeded). The gain of the second row over the first (their mean, and the better of the
two) is what a second family is worth at a fixed size. Both rigs are in every fit. The
foreign meshes reach nothing here.
Writes reports/family_diversity.{json,md}.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed
from sklearn.base import BaseEstimator

from model_export.bundles.wide import (
    columns,
    fit_model,
    make_model,
    study_features,
    study_parser,
    write_study,
)
from model_export.datasets.wide_set import family_of

DESCRIPTORS = ("size", "fpfh")
SEED = 0


def fits(family: np.ndarray, seed: int = SEED) -> list[dict[str, Any]]:
    """Every fit to make: for each family held out and each pair of the other families, `n`
    rows of either family of the pair alone and `n` of both (half each), `n` the smaller
    family's size."""
    names = list(np.unique(family))
    rng = np.random.default_rng(seed)
    out = []
    for held in names:
        others = [f for f in names if f != held]
        rows = {f: rng.permutation(np.flatnonzero(family == f)) for f in others}
        test = np.flatnonzero(family == held)
        for pair in combinations(others, 2):
            n = min(len(rows[f]) for f in pair)
            both = " + ".join(pair)
            for f in pair:
                out.append({"held_out": held, "pair": both, "fitted_on": f, "train": rows[f][:n],
                            "test": test})  # fmt: skip
            half = np.concatenate([rows[pair[0]][: n // 2], rows[pair[1]][: n - n // 2]])
            out.append({"held_out": held, "pair": both, "fitted_on": both, "train": half,
                        "test": test})  # fmt: skip
    return out


def score(make: Callable[[], BaseEstimator], x: np.ndarray, labels: np.ndarray,
          fit: dict[str, Any]) -> float:  # fmt: skip
    model = fit_model(make(), x[fit["train"]], labels[fit["train"]])
    return float((model.predict(x[fit["test"]]) == labels[fit["test"]]).mean())


def diversity_rows(x: np.ndarray, labels: np.ndarray, family: np.ndarray,
                   make: Callable[[], BaseEstimator], workers: int = 1
                   ) -> list[dict[str, Any]]:  # fmt: skip
    """One row per family held out and pair of other families: the accuracy of each fit, and
    the gain of both families over one alone (the mean of the two)."""
    todo = fits(family)
    accuracy = Parallel(n_jobs=workers)(delayed(score)(make, x, labels, f) for f in todo)
    rows = []
    for held, pair in dict.fromkeys((f["held_out"], f["pair"]) for f in todo):
        mine = [(f, a) for f, a in zip(todo, accuracy, strict=True)
                if (f["held_out"], f["pair"]) == (held, pair)]  # fmt: skip
        alone = {f["fitted_on"]: round(a, 4) for f, a in mine if " + " not in f["fitted_on"]}
        both = next(round(a, 4) for f, a in mine if " + " in f["fitted_on"])
        mean_alone = float(np.mean(list(alone.values())))
        rows.append({
            "held_out": held,
            "captures_fitted": int(len(mine[0][0]["train"])),
            "captures_scored": int(len(mine[0][0]["test"])),
            "alone": alone,
            "mean_alone": round(mean_alone, 4),
            "both": both,
            "gain": round(both - mean_alone, 4),
            "gain_over_better": round(both - max(alone.values()), 4),
        })  # fmt: skip
    return rows


def markdown(r: dict[str, Any]) -> str:
    lines = [
        "# More design families, or more garments of the same ones",
        "",
        "**Synthetic data only** (the wide training set). Run: `python -m "
        f"model_export.evaluation.family_diversity` ({r['seconds']:.0f} s on 2 cores, features "
        f"cached). {r['what']} Accuracy on the family held out.",
        "",
        "| held out | captures fitted | one other family alone (each) | mean | both, half each "
        "| gain over the mean | over the better |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in r["rows"]:
        alone = "; ".join(f"{f} {a:.3f}" for f, a in row["alone"].items())
        lines.append(f"| {row['held_out']} ({row['captures_scored']}) | {row['captures_fitted']} "
                     f"| {alone} | {row['mean_alone']:.3f} | {row['both']:.3f} "
                     f"| {row['gain']:+.3f} | {row['gain_over_better']:+.3f} |")  # fmt: skip
    if r["rows"]:
        lines += [
            "",
            f"Mean gain of a second family at the same size: **{r['mean_gain']:+.3f}** "
            f"over one alone, **{r['mean_gain_over_better']:+.3f}** over the better one.",
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/family_diversity.json"))
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    started = time.perf_counter()
    features, tags, _, labels, _ = study_features(a)
    x = features[:, columns(DESCRIPTORS)]
    rows = diversity_rows(x, labels, family_of(tags), lambda: make_model("mlp5", 0.0),
                          a.workers)  # fmt: skip
    report = {
        "what": "The default recipe (encoder + size + FPFH, seed ensemble of five MLPs) on the "
        f"wide set's {len(labels)} captures, each design family held out, fitted on the same "
        "number of captures of one other family or of both.",
        "rows": rows,
        "mean_gain": round(float(np.mean([r["gain"] for r in rows])), 4) if rows else None,
        "mean_gain_over_better": (
            round(float(np.mean([r["gain_over_better"] for r in rows])), 4) if rows else None
        ),
        "seconds": round(time.perf_counter() - started, 1),
    }
    write_study(report, a.out, markdown(report))
    return report


if __name__ == "__main__":
    main()
