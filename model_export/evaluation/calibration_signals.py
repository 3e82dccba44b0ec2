"""Which measure of an input's strangeness should set the default bundle's temperature.

    python -m model_export.evaluation.calibration_signals [--shards N]

The default bundle's probabilities are softened by a temperature that rises with the input's
Mahalanobis distance from the training features (`service.pipeline.novelty`). It leaves the
bundle underconfident on the benchmark's sources that are easier than a held-out family. Here,
two other measures beside it, alone and together, each the exponent of one more factor of the
temperature (T = exp(a) * s1 ** b1 * s2 ** b2 ...):

- `distance`: the shipped one, the Mahalanobis distance per dimension relative to the training
  median (`novelty.distance_statistics`);
- `neighbours`: the mean Euclidean distance to the `NEIGHBOURS` nearest training rows in the
  standardised feature's first `PCA_DIMS` principal components, relative to the training rows'
  own median (the deep-nearest-neighbour out-of-distribution score);
- `spread`: how far the five members' probabilities lie from their mean (the root of the mean
  squared difference), a measure of their disagreement.

The predictions: the default recipe (the seed ensemble on encoder + size + FPFH) fitted on the
rest of each split of the wide set and predicting its test part, for the same splits as the
shipped temperature (each design family or rig held out, and five folds of items;
`bundles.novelty`). Each split is cached under data/cache/calibration_signals (a stopped run
resumes). Each calibration is scored cross-fitted: for every split in turn, its exponents
fitted (by the negative log-likelihood, as the shipped one) on the other splits' predictions
of captures not in this split's test part, and its ECE measured on this split. The rule, fixed
before the run: a measure replaces the shipped one only if its mean ECE over the splits is at
least `MIN_GAIN` lower and no split's is more than `MAX_SPLIT_LOSS` higher. The foreign meshes
reach nothing here. Writes reports/calibration_signals.{json,md}.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from model_export.bundles.novelty import B_MAX, distance_statistics, item_splits
from model_export.bundles.scoring import expected_calibration_error, softmax_nll
from model_export.bundles.wide import (
    columns,
    family_splits,
    fit_model,
    make_model,
    study_features,
    study_parser,
    write_study,
)
from service.pipeline.novelty import NoveltyTemperature, logits_of, softmax

DESCRIPTORS = ("size", "fpfh")
NEIGHBOURS = 10
PCA_DIMS = 64
MIN_GAIN = 0.01
MAX_SPLIT_LOSS = 0.01
SIGNALS = ("distance", "neighbours", "spread")
# Each calibration: the measures whose powers multiply the temperature (None: no temperature).
CALIBRATIONS: dict[str, tuple[str, ...] | None] = {
    "none": None,
    "one temperature": (),
    "distance (shipped)": ("distance",),
    "neighbours": ("neighbours",),
    "spread": ("spread",),
    "distance + spread": ("distance", "spread"),
    "distance + neighbours": ("distance", "neighbours"),
    "distance + neighbours + spread": ("distance", "neighbours", "spread"),
}
SHIPPED = "distance (shipped)"
# Each measure's floor before its logarithm, and its power's bounds: the two distances as the
# shipped curve has them (`novelty.temperature_of`, `novelty.fit_temperature_curve`: floored at
# a hundredth of the training median, a power in [0, B_MAX]); the spread's either sign.
FLOOR = {"distance": 1e-2, "neighbours": 1e-2, "spread": 1e-3}
POWER_BOUNDS = {"distance": (0.0, B_MAX), "neighbours": (0.0, B_MAX), "spread": (-B_MAX, B_MAX)}


def neighbour_distance(z_train: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(n,) mean distance of each row of `z` to its `NEIGHBOURS` nearest rows of `z_train`
    (standardised) in their first `PCA_DIMS` principal components, relative to the median of the
    same for every seventh training row (its own row left out)."""
    mean = z_train.mean(axis=0)
    axes = np.linalg.svd(z_train - mean, full_matrices=False)[2][:PCA_DIMS].T
    train = (z_train - mean) @ axes
    tree = cKDTree(train)
    k = min(NEIGHBOURS, len(train) - 1)
    own = tree.query(train[::7], k=k + 1)[0][:, 1:].mean(axis=1)
    return tree.query((z - mean) @ axes, k=k)[0].reshape(len(z), -1).mean(axis=1) / np.median(own)


def member_spread(members: np.ndarray) -> np.ndarray:
    """(n,) root mean squared difference of the members' probabilities (M, n, C) from their
    mean."""
    p = np.stack([softmax(m) for m in members])
    return np.sqrt(((p - p.mean(axis=0)) ** 2).sum(axis=2).mean(axis=0))


def held_out_part(x: np.ndarray, labels: np.ndarray, train: np.ndarray, test: np.ndarray
                  ) -> dict[str, np.ndarray]:  # fmt: skip
    """The recipe fitted on `train`, on `test`: mean logits, the truth's column and each
    measure."""
    model = fit_model(make_model("mlp5", 0.0), x[train], labels[train])
    location, whitening, d0 = distance_statistics(model, x[train])
    probe = NoveltyTemperature(model, location, whitening, d0, 0.0, 0.0)
    z_train, z = model[:-1].transform(x[train]), model[:-1].transform(x[test])
    members = np.stack([logits_of(e, z) for e in model[-1].estimators_])
    return {
        "test": test,
        "logits": members.mean(axis=0),
        "truth": np.searchsorted(model.classes_, labels[test]),
        "distance": probe.distance(x[test]),
        "neighbours": neighbour_distance(np.asarray(z_train), np.asarray(z)),
        "spread": member_spread(members),
    }


def log_temperature(theta: np.ndarray, part: dict[str, np.ndarray], use: tuple[str, ...]
                    ) -> np.ndarray:  # fmt: skip
    out = np.full(len(part["truth"]), float(theta[0]))
    for power, signal in zip(theta[1:], use, strict=True):
        out += power * np.log(np.maximum(part[signal], FLOOR[signal]))
    return out


def fit_powers(pool: dict[str, np.ndarray], use: tuple[str, ...]) -> np.ndarray:
    """(a, b1, ...) minimising the NLL of softmax(logits / T) on the pooled predictions."""

    def nll(theta: np.ndarray) -> float:
        return softmax_nll(pool["logits"], pool["truth"], np.exp(log_temperature(theta, pool, use)))

    bounds = [(-3.0, 3.0)] + [POWER_BOUNDS[signal] for signal in use]
    return minimize(nll, np.zeros(1 + len(use)), method="L-BFGS-B", bounds=bounds).x


def pooled(parts: dict[str, dict[str, np.ndarray]], scored: str) -> dict[str, np.ndarray]:
    """Every other split's predictions of the captures outside `scored`'s test part."""
    outside = [
        (p, ~np.isin(p["test"], parts[scored]["test"])) for n, p in parts.items() if n != scored
    ]
    keys = ("logits", "truth", *SIGNALS)
    return {k: np.concatenate([p[k][keep] for p, keep in outside]) for k in keys}


def cross_fitted(parts: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, Any]]:
    """Each calibration's ECE on every split, its powers fitted on the others'."""
    out: dict[str, dict[str, Any]] = {}
    for name, use in CALIBRATIONS.items():
        ece: dict[str, float] = {}
        for split, part in parts.items():
            p = softmax(part["logits"])
            if use is not None:
                theta = fit_powers(pooled(parts, split), use)
                p = softmax(part["logits"] / np.exp(log_temperature(theta, part, use))[:, None])
            ece[split] = round(expected_calibration_error(p, part["truth"])[0], 4)
        everything = {k: np.concatenate([p[k] for p in parts.values()])
                      for k in ("logits", "truth", *SIGNALS)}  # fmt: skip
        powers = [] if use is None else [round(float(t), 4) for t in fit_powers(everything, use)]
        out[name] = {"ece": ece, "mean": round(float(np.mean(list(ece.values()))), 4),
                     "powers_on_all": powers}  # fmt: skip
    return out


def adopt(rows: dict[str, dict[str, Any]]) -> str:
    shipped = rows[SHIPPED]
    best, best_mean = SHIPPED, shipped["mean"]
    for name, r in rows.items():
        gain = shipped["mean"] - r["mean"]
        worst = max(r["ece"][s] - shipped["ece"][s] for s in shipped["ece"])
        if gain >= MIN_GAIN and worst <= MAX_SPLIT_LOSS and r["mean"] < best_mean:
            best, best_mean = name, r["mean"]
    return best


def markdown(r: dict[str, Any]) -> str:
    splits = list(r["calibrations"][SHIPPED]["ece"])
    lines = [
        "# Which measure of strangeness should set the temperature",
        "",
        "**Synthetic data only** (the wide training set). Run: `python -m "
        f"model_export.evaluation.calibration_signals` ({r['seconds']:.0f} s on 2 cores, "
        f"{r['splits_fitted']} of the {len(r['splits'])} splits fitted in this run, the rest read "
        "from the cache). "
        f"{r['what']} ECE of the top probability (10 bins) on each split, each calibration's "
        "powers fitted on the other splits' predictions of other captures.",
        "",
        "| calibration | mean | " + " | ".join(splits) + " | log T: a, powers (on all) |",
        "|---|---|" + "---|" * len(splits) + "---|",
    ]
    for name, row in r["calibrations"].items():
        cells = " | ".join(f"{row['ece'][s]:.3f}" for s in splits)
        powers = ", ".join(f"{p:.2f}" for p in row["powers_on_all"]) or "-"
        lines.append(f"| {name} | {row['mean']:.3f} | {cells} | {powers} |")
    lines += [
        "",
        "Held-out accuracy and the measures' medians on each split:",
        "",
        "| split | captures | accuracy | distance | neighbours | spread |",
        "|---|---|---|---|---|---|",
    ]
    for s, row in r["splits"].items():
        measures = f"{row['distance']:.2f} | {row['neighbours']:.2f} | {row['spread']:.3f}"
        lines.append(f"| {s} | {row['captures']} | {row['accuracy']:.3f} | {measures} |")
    lines += [
        "",
        f"Rule (fixed before the run): replace the shipped distance only with a calibration "
        f"at least {MIN_GAIN:.2f} lower in mean ECE and at most {MAX_SPLIT_LOSS:.2f} higher on "
        f"every split. **Chosen: {r['chosen']}.**",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/calibration_signals.json"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--signals-cache", type=Path, default=Path("data/cache/calibration_signals"),
                    help="where each split's predictions are kept")  # fmt: skip
    a = ap.parse_args(argv)
    started = time.perf_counter()
    features, tags, _, labels, groups = study_features(a)
    x = features[:, columns(DESCRIPTORS)]
    splits = dict(zip(groups, family_splits(groups), strict=True))
    splits |= {f"items {k}": s for k, s in enumerate(item_splits(tags["item"].astype(str)))}
    key = hashlib.sha256(np.ascontiguousarray(x).tobytes()).hexdigest()[:12]
    cache = a.signals_cache / key
    cache.mkdir(parents=True, exist_ok=True)
    todo = [(n, s) for k, (n, s) in enumerate(splits.items()) if not (cache / f"{k}.npz").exists()]

    def one(name: str, split: tuple[np.ndarray, np.ndarray]) -> None:
        part: dict[str, Any] = held_out_part(x, labels, *split)
        np.savez(cache / f"{list(splits).index(name)}.npz", **part)
        print(f"  {name}: {len(split[1])} captures ({time.perf_counter() - started:.0f} s)",
              flush=True)  # fmt: skip

    Parallel(n_jobs=a.workers)(delayed(one)(n, s) for n, s in todo)
    parts = {}
    for k, name in enumerate(splits):
        with np.load(cache / f"{k}.npz") as npz:
            parts[name] = {f: npz[f] for f in npz.files}
    rows = cross_fitted(parts)
    report = {
        "what": "The default recipe (encoder + size + FPFH, seed ensemble of five MLPs) fitted "
        f"on the rest of each split of the wide set's {len(labels)} captures, predicting its "
        "test part.",
        "selection": "cross-fitted ECE over the shipped temperature's splits (families or rigs "
        "held out, and five folds of items)",
        "neighbours": NEIGHBOURS,
        "pca_dims": PCA_DIMS,
        "rule": {"min_gain": MIN_GAIN, "max_split_loss": MAX_SPLIT_LOSS, "reference": SHIPPED},
        "splits": {
            n: {
                "captures": int(len(p["truth"])),
                "accuracy": round(float((p["logits"].argmax(1) == p["truth"]).mean()), 4),
                **{s: round(float(np.median(p[s])), 4) for s in SIGNALS},
            }
            for n, p in parts.items()
        },
        "calibrations": rows,
        "splits_fitted": len(todo),
        "chosen": adopt(rows),
        "seconds": round(time.perf_counter() - started, 1),
    }
    write_study(report, a.out, markdown(report))
    return report


if __name__ == "__main__":
    main()
