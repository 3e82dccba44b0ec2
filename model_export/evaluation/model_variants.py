"""Other classifiers on the default bundle's own features, chosen the way the default was.

    python -m model_export.evaluation.model_variants [--shards N]

The default bundle fits a logistic regression on the encoder's feature (int8, averaged over
four turned draws) with size and FPFH appended (`model_export.bundles.wide`). Here the same
features meet models that a careful engineer would try next, each scored by leaving one
wide-set group out (`bundles.wide.family_groups`: a design family with its solver, or a rig),
the mean accuracy over the held-out groups:

- the shipped logistic regression (C = 0.03), the reference;
- the same, class-balanced (`class_weight="balanced"`: a held-out group takes some classes'
  rows more than others' out of the fit);
- gradient-boosted trees (`HistGradientBoostingClassifier`), which split on the few
  descriptor columns where a linear model weighs them all;
- a multi-layer perceptron (one hidden layer of 256, early stopping on a tenth of the fit);
- an RBF kernel machine: a Nystroem map (1,000 components) then the logistic regression.

All of them are served by scikit-learn. The rule, fixed before the run (`adopt`): a variant
replaces the shipped model only if its mean held-out accuracy is at least `MIN_GAIN` above the
shipped one's and it is no more than `MAX_GROUP_LOSS` below it on any held-out group. The
foreign meshes reach nothing here. Writes reports/model_variants.{json,md}.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed
from sklearn.base import BaseEstimator
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.kernel_approximation import Nystroem
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from tqdm import tqdm

from model_export.bundles.wide import (
    columns,
    make_model,
    served_features,
    study_parser,
    write_study,
)
from model_export.datasets.wide_set import family_groups

SHIPPED = "logistic regression C=0.03 (shipped)"
DESCRIPTORS = ("size", "fpfh")
MIN_GAIN = 0.01
MAX_GROUP_LOSS = 0.01


def variants(seed: int = 0) -> dict[str, BaseEstimator]:
    """Every model tried, untrained, by name; the shipped one first. The MLP is the one
    `bundles.wide` fits (`make_model("mlp")`, its seed fixed at 0), not drawn from `seed`."""

    def logreg(**kw: Any) -> LogisticRegression:
        return LogisticRegression(C=0.03, max_iter=5000, **kw)

    return {
        SHIPPED: make_pipeline(StandardScaler(), logreg()),
        "logistic regression C=0.03, class-balanced": make_pipeline(
            StandardScaler(), logreg(class_weight="balanced")
        ),
        "gradient-boosted trees (200 rounds)": HistGradientBoostingClassifier(
            max_iter=200, learning_rate=0.1, early_stopping=False, random_state=seed
        ),
        "MLP (256 hidden, early stopping)": make_model("mlp", 0.0),
        "RBF kernel (Nystroem 1000) + logistic regression C=0.03": make_pipeline(
            StandardScaler(),
            Nystroem(kernel="rbf", n_components=1000, random_state=seed),
            logreg(),
        ),
    }


def _held_out(name: str, x: np.ndarray, labels: np.ndarray, held: np.ndarray) -> float:
    model = variants()[name].fit(x[~held], labels[~held])
    return float((model.predict(x[held]) == labels[held]).mean())


def adopt(rows: list[dict[str, Any]]) -> str:
    """The variant the rule picks: the shipped one unless another gains `MIN_GAIN` in mean
    held-out accuracy and loses no more than `MAX_GROUP_LOSS` on any group (the best such)."""
    shipped = next(r for r in rows if r["variant"] == SHIPPED)
    best, best_mean = SHIPPED, shipped["mean"]
    for r in rows:
        gain = r["mean"] - shipped["mean"]
        worst = min(r["held_out"][g] - shipped["held_out"][g] for g in shipped["held_out"])
        if gain >= MIN_GAIN and worst >= -MAX_GROUP_LOSS and r["mean"] > best_mean:
            best, best_mean = r["variant"], r["mean"]
    return best


def markdown(report: dict[str, Any]) -> str:
    groups = list(report["variants"][0]["held_out"])
    lines = [
        "# Other classifiers on the default bundle's features",
        "",
        "**Synthetic data only** (the wide training set). Run: `python -m "
        f"model_export.evaluation.model_variants` ({report['seconds']:.0f} s on 2 cores, "
        "features cached). Features: " + report["features"] + ". Each group held out in turn, "
        "fitted on the rest; accuracy on the held-out group.",
        "",
        "| model | mean | " + " | ".join(groups) + " |",
        "|---|---|" + "---|" * len(groups),
    ]
    for r in report["variants"]:
        cells = " | ".join(f"{r['held_out'][g]:.3f}" for g in groups)
        lines.append(f"| {r['variant']} | {r['mean']:.4f} | {cells} |")
    lines += [
        "",
        f"Rule (fixed before the run): replace the shipped model only with a variant at least "
        f"{report['rule']['min_gain']:.2f} above it in mean held-out accuracy and at most "
        f"{report['rule']['max_group_loss']:.2f} below it on every group. "
        f"**Chosen: {report['chosen']}.**",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/model_variants.json"))
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    started = time.perf_counter()
    features, tags, prep, _ = served_features(a.wide, a.encoder_bundle / "encoder.onnx", a.cache,
                                              a.workers, 4, True, True, a.shards)  # fmt: skip
    labels = tags["label"].astype(str)
    groups = {k: g for k, g in family_groups(tags).items() if g.any() and not g.all()}
    x = features[:, columns(DESCRIPTORS)]
    names = list(variants())
    jobs = [(n, g) for n in names for g in groups]
    scores = Parallel(n_jobs=a.workers)(
        delayed(_held_out)(n, x, labels, groups[g]) for n, g in tqdm(jobs, desc="variant x group")
    )
    rows = []
    for n in names:
        acc = {g: round(s, 4) for (m, g), s in zip(jobs, scores, strict=True) if m == n}
        rows.append(
            {"variant": n, "held_out": acc, "mean": round(float(np.mean(list(acc.values()))), 4)}
        )
        print(f"  {n:58s} mean held-out {rows[-1]['mean']:.4f}", flush=True)
    report = {
        "selection": "leave one wide-set group out, mean accuracy (as bundles.wide)",
        "features": f"encoder (int8, {prep.test_time_samples} turned draws) + size + FPFH, "
        f"{x.shape[1]} columns, {len(labels)} captures",
        "rule": {"min_gain": MIN_GAIN, "max_group_loss": MAX_GROUP_LOSS},
        "variants": rows,
        "chosen": adopt(rows),
        "seconds": round(time.perf_counter() - started, 1),
    }
    write_study(report, a.out, markdown(report))
    return report


if __name__ == "__main__":
    main()
