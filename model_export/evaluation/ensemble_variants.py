"""The shipped seed ensemble against wider ensembles, chosen the way it was.

    python -m model_export.evaluation.ensemble_variants [--shards N]

The default bundle answers with the mean logits of five MLPs that differ by seed alone
(`mlp_variants` chose it). Their errors on an unseen design family are alike, so the ensemble
gains little more than a seed's spread. Here, on the same features and the same
leave-one-group-out split (`bundles.wide.family_groups`), ensembles whose members differ more:

- the shipped five seeds, the reference;
- ten seeds: is five enough;
- five seeds, each on its own bootstrap of the rows (bagging: the members see different rows);
- five seeds fitted with family-balanced sample weights: every design family of the fit (a
  family with its solver) weighs the same in it, so the largest family does not set the
  boundary that an unseen family meets;
- the five seeds and gradient-boosted trees (model_variants' 200 rounds), the mean of the two
  models' logits: trees split on a few descriptor columns where the MLP weighs them all;
- the five seeds and the logistic regression (C = 0.03) the same way: a linear boundary beside
  the MLP's.

Every part is served by scikit-learn (`service.pipeline.ensemble`). The rule is
`model_variants.adopt`'s, fixed before the run, with the shipped ensemble as the reference: a
variant replaces it only if its mean held-out accuracy is at least `MIN_GAIN` above and it is
no more than `MAX_GROUP_LOSS` below on any group. The foreign meshes reach nothing here.
Writes reports/ensemble_variants.{json,md}.
"""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.pipeline import Pipeline

from model_export.bundles.wide import (
    ENSEMBLE_SEEDS,
    columns,
    fit_model,
    make_model,
    study_features,
    study_parser,
    write_study,
)
from model_export.datasets.wide_set import family_of
from model_export.evaluation.model_variants import (
    rule_text,
    score_variants,
    study_intro,
    study_report,
    variant_rows,
)

SHIPPED = f"MLP seed ensemble, {ENSEMBLE_SEEDS} seeds (shipped)"
BALANCED = f"{ENSEMBLE_SEEDS} seeds, family-balanced sample weights"
DESCRIPTORS = ("size", "fpfh")


def variants() -> dict[str, BaseEstimator]:
    """Every ensemble tried, untrained, by name (`bundles.wide.make_model`'s, which
    `bundles.wide --model` fits); the shipped one first."""
    return {
        SHIPPED: make_model("mlp5", 0.0),
        f"{2 * ENSEMBLE_SEEDS} seeds (mlp10)": make_model("mlp10", 0.0),
        f"{ENSEMBLE_SEEDS} seeds, each on a bootstrap of the rows (mlp5-bagged)":
            make_model("mlp5-bagged", 0.0),
        BALANCED: make_model("mlp5", 0.0),
        f"{ENSEMBLE_SEEDS} seeds + gradient-boosted trees (200 rounds), mean logits (mlp5+trees)":
            make_model("mlp5+trees", 0.0),
        f"{ENSEMBLE_SEEDS} seeds + logistic regression C=0.03, mean logits (mlp5+logreg)":
            make_model("mlp5+logreg", 0.0),
    }  # fmt: skip


def family_weights(families: np.ndarray) -> np.ndarray:
    """(n,) sample weights under which every family in `families` weighs the same, their mean
    1 (each family's weight its share of the rows' inverse)."""
    names, index, counts = np.unique(families, return_inverse=True, return_counts=True)
    return len(families) / (len(names) * counts[index])


def _held_out(name: str, x: np.ndarray, labels: np.ndarray, held: np.ndarray,
              families: np.ndarray) -> float:  # fmt: skip
    """Held-out accuracy of the variant fitted on the rest."""
    model = variants()[name]
    if name == BALANCED:
        assert isinstance(model, Pipeline)
        step = model.steps[-1][0]
        model = model.fit(
            x[~held], labels[~held], **{f"{step}__sample_weight": family_weights(families[~held])}
        )
    else:
        model = fit_model(model, x[~held], labels[~held])
    return float((model.predict(x[held]) == labels[held]).mean())


def markdown(report: dict[str, Any]) -> str:
    lines = [
        *study_intro(
            report, "The shipped seed ensemble against wider ensembles", "ensemble_variants"
        ),
        rule_text(report, "ensemble"),
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/ensemble_variants.json"))
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    started = time.perf_counter()
    features, tags, prep, labels, groups = study_features(a)
    featured = time.perf_counter()
    x = features[:, columns(DESCRIPTORS)]
    held_out = partial(_held_out, families=family_of(tags))
    rows = variant_rows(score_variants(held_out, list(variants()), x, labels, groups, a.workers))
    report = study_report(rows, x, labels, prep, SHIPPED, time.perf_counter() - featured,
                          featured - started)  # fmt: skip
    write_study(report, a.out, markdown(report))
    return report


if __name__ == "__main__":
    main()
