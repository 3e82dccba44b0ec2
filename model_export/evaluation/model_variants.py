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
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed
from sklearn.base import BaseEstimator
from sklearn.kernel_approximation import Nystroem
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from tqdm import tqdm

from model_export.bundles.wide import (
    boosted_trees,
    columns,
    make_model,
    study_features,
    study_parser,
    write_study,
)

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
        "gradient-boosted trees (200 rounds)": boosted_trees(seed),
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


def adopt(rows: list[dict[str, Any]], reference: str = SHIPPED) -> str:
    """The variant the rule picks: the `reference` (the shipped one) unless another gains
    `MIN_GAIN` in mean held-out accuracy and loses no more than `MAX_GROUP_LOSS` on any group
    (the best such)."""
    shipped = next(r for r in rows if r["variant"] == reference)
    best, best_mean = reference, shipped["mean"]
    for r in rows:
        gain = r["mean"] - shipped["mean"]
        worst = min(r["held_out"][g] - shipped["held_out"][g] for g in shipped["held_out"])
        if gain >= MIN_GAIN and worst >= -MAX_GROUP_LOSS and r["mean"] > best_mean:
            best, best_mean = r["variant"], r["mean"]
    return best


def held_out_table(rows: list[dict[str, Any]]) -> list[str]:
    """Markdown rows: one per variant, its mean and each group's held-out accuracy."""
    groups = list(rows[0]["held_out"])
    lines = ["| model | mean | " + " | ".join(groups) + " |", "|---|---|" + "---|" * len(groups)]
    for r in rows:
        cells = " | ".join(f"{r['held_out'][g]:.3f}" for g in groups)
        lines.append(f"| {r['variant']} | {r['mean']:.4f} | {cells} |")
    return lines


def rule_text(report: dict[str, Any], what: str) -> str:
    """The report's rule and its choice, in a sentence (`what` the shipped one is)."""
    return (
        f"Rule (fixed before the run): replace the shipped {what} only with a variant at least "
        f"{report['rule']['min_gain']:.2f} above it in mean held-out accuracy and at most "
        f"{report['rule']['max_group_loss']:.2f} below it on every group. "
        f"**Chosen: {report['chosen']}.**"
    )


def score_variants(
    held_out: Callable[[str, np.ndarray, np.ndarray, np.ndarray], Any],
    names: list[str], x: np.ndarray, labels: np.ndarray, groups: dict[str, np.ndarray],
    workers: int,
) -> dict[tuple[str, str], Any]:  # fmt: skip
    """`held_out(name, x, labels, held)` of every variant and group, `workers` side by side."""
    jobs = [(n, g) for n in names for g in groups]
    scores = Parallel(n_jobs=workers)(
        delayed(held_out)(n, x, labels, groups[g]) for n, g in tqdm(jobs, desc="variant x group")
    )
    return dict(zip(jobs, scores, strict=True))


def variant_rows(accuracy: dict[tuple[str, str], float]) -> list[dict[str, Any]]:
    """One row per variant (in the order scored): its held-out accuracy per group and mean."""
    rows = []
    for n in dict.fromkeys(name for name, _ in accuracy):
        acc = {g: round(s, 4) for (m, g), s in accuracy.items() if m == n}
        rows.append(
            {"variant": n, "held_out": acc, "mean": round(float(np.mean(list(acc.values()))), 4)}
        )
        print(f"  {n:58s} mean held-out {rows[-1]['mean']:.4f}", flush=True)
    return rows


def study_report(rows: list[dict[str, Any]], x: np.ndarray, labels: np.ndarray, prep: Any,
                 reference: str, seconds: float, feature_seconds: float | None = None,
                 **extra: Any) -> dict[str, Any]:  # fmt: skip
    """A variant study's report: its selection, features, rule (with `reference`, the shipped
    model), scored `rows`, `extra` entries, the rule's choice and the seconds it took."""
    report: dict[str, Any] = {
        "selection": "leave one wide-set group out, mean accuracy (as bundles.wide)",
        "features": f"encoder (int8, {prep.test_time_samples} turned draws) + size + FPFH, "
        f"{x.shape[1]} columns, {len(labels)} captures",
        "rule": {"min_gain": MIN_GAIN, "max_group_loss": MAX_GROUP_LOSS, "reference": reference},
        "variants": rows,
        **extra,
        "chosen": adopt(rows, reference),
        "seconds": round(seconds, 1),
    }
    if feature_seconds is not None:
        report["feature_seconds"] = round(feature_seconds, 1)
    return report


def study_intro(report: dict[str, Any], title: str, module: str) -> list[str]:
    """A variant study's markdown title, run line and held-out table."""
    loading = ("features cached" if "feature_seconds" not in report else
               f"and {report['feature_seconds']:.0f} s to load the features, computed where not "
               "cached")  # fmt: skip
    return [
        f"# {title}",
        "",
        "**Synthetic data only** (the wide training set). Run: `python -m "
        f"model_export.evaluation.{module}` ({report['seconds']:.0f} s on 2 cores, {loading}). "
        "Features: " + report["features"] + ". Each group held out in turn, "
        "fitted on the rest; accuracy on the held-out group.",
        "",
        *held_out_table(report["variants"]),
        "",
    ]


def markdown(report: dict[str, Any]) -> str:
    lines = [
        *study_intro(
            report, "Other classifiers on the default bundle's features", "model_variants"
        ),
        rule_text(report, "model"),
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/model_variants.json"))
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    started = time.perf_counter()
    features, _, prep, labels, groups = study_features(a)
    x = features[:, columns(DESCRIPTORS)]
    rows = variant_rows(score_variants(_held_out, list(variants()), x, labels, groups, a.workers))
    report = study_report(rows, x, labels, prep, SHIPPED, time.perf_counter() - started)
    write_study(report, a.out, markdown(report))
    return report


if __name__ == "__main__":
    main()
