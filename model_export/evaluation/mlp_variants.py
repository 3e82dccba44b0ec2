"""The shipped MLP against its seed ensemble and two other MLPs, chosen the way it was.

    python -m model_export.evaluation.mlp_variants [--shards N]

`model_export.evaluation.model_variants` chose the MLP (one hidden layer of 256, early
stopping, seed 0) over the logistic regression. One MLP fit is one draw of its random start:
refitted from another seed it answers differently on a few percent of garments. Here, on the
same features and the same leave-one-group-out split (`bundles.wide.family_groups`):

- the shipped MLP, the reference;
- its seed ensemble (`make_model("mlp5")`: five MLPs from seeds 0-4, mean logits,
  `service.pipeline.ensemble`), whose members are also scored one by one, so the spread of a
  single fit over seeds is measured beside it;
- the MLP with ten times the L2 penalty (alpha 0.1): smoother boundaries may travel better to
  an unseen family;
- the MLP with two hidden layers (256, 128).

The rule is `model_variants.adopt`'s, fixed before the run, with the shipped MLP as the
reference: a variant replaces it only if its mean held-out accuracy is at least `MIN_GAIN`
above and it is no more than `MAX_GROUP_LOSS` below on any group. The foreign meshes reach
nothing here. Writes reports/mlp_variants.{json,md}.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator

from model_export.bundles.wide import (
    ENSEMBLE_SEEDS,
    columns,
    fit_model,
    make_model,
    study_features,
    study_parser,
    write_study,
)
from model_export.evaluation.model_variants import (
    rule_text,
    score_variants,
    study_intro,
    study_report,
    variant_rows,
)

SHIPPED = "MLP (256 hidden, early stopping, seed 0) (shipped)"
ENSEMBLE = f"MLP seed ensemble ({ENSEMBLE_SEEDS} seeds, mean logits)"
DESCRIPTORS = ("size", "fpfh")


def variants() -> dict[str, BaseEstimator]:
    """Every model tried, untrained, by name; the shipped one first."""
    stronger = make_model("mlp", 0.0)  # a fresh pipeline each call: set in place
    stronger.steps[-1][1].set_params(alpha=0.1)
    deeper = make_model("mlp", 0.0)
    deeper.steps[-1][1].set_params(hidden_layer_sizes=(256, 128))
    return {
        SHIPPED: make_model("mlp", 0.0),
        ENSEMBLE: make_model("mlp5", 0.0),
        "MLP, L2 alpha 0.1": stronger,
        "MLP, two hidden layers (256, 128)": deeper,
    }


def _held_out(name: str, x: np.ndarray, labels: np.ndarray, held: np.ndarray
              ) -> tuple[float, list[float]]:  # fmt: skip
    """Held-out accuracy of the variant fitted on the rest, and of each ensemble member."""
    model = fit_model(variants()[name], x[~held], labels[~held])
    accuracy = float((model.predict(x[held]) == labels[held]).mean())
    final = model.steps[-1][1]
    members = []
    if hasattr(final, "estimators_"):
        z = model[:-1].transform(x[held])
        members = [float((e.predict(z) == labels[held]).mean()) for e in final.estimators_]
    return accuracy, members


def markdown(report: dict[str, Any]) -> str:
    groups = list(report["variants"][0]["held_out"])
    spread = report["single_seeds"]
    lines = [
        *study_intro(
            report, "The shipped MLP against its seed ensemble and other MLPs", "mlp_variants"
        ),
        f"One MLP per seed (the ensemble's members, seeds 0-{ENSEMBLE_SEEDS - 1}), held-out "
        "accuracy per group, min / mean / max over the seeds:",
        "",
        "| | mean | " + " | ".join(groups) + " |",
        "|---|---|" + "---|" * len(groups),
        "| single seeds | " + f"{spread['mean']['min']:.4f} / {spread['mean']['mean']:.4f} / "
        f"{spread['mean']['max']:.4f} | "
        + " | ".join(
            f"{spread['held_out'][g]['min']:.3f} / {spread['held_out'][g]['mean']:.3f}"
            f" / {spread['held_out'][g]['max']:.3f}"
            for g in groups
        )  # fmt: skip
        + " |",
        "",
        rule_text(report, "MLP"),
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/mlp_variants.json"))
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    started = time.perf_counter()
    features, _, prep, labels, groups = study_features(a)
    featured = time.perf_counter()
    x = features[:, columns(DESCRIPTORS)]
    scores = score_variants(_held_out, list(variants()), x, labels, groups, a.workers)
    rows = variant_rows({job: accuracy for job, (accuracy, _) in scores.items()})
    members = {g: each for (n, g), (_, each) in scores.items() if n == ENSEMBLE}
    per_seed_mean = np.mean([members[g] for g in groups], axis=0)

    def spread(values: Any) -> dict[str, float]:
        v = np.asarray(values, dtype=np.float64)
        return {"min": round(float(v.min()), 4), "mean": round(float(v.mean()), 4),
                "max": round(float(v.max()), 4)}  # fmt: skip

    report = study_report(
        rows,
        x,
        labels,
        prep,
        SHIPPED,
        time.perf_counter() - featured,
        featured - started,
        single_seeds={
            "held_out": {g: spread(members[g]) for g in groups},
            "mean": spread(per_seed_mean),
            "per_seed": {g: [round(s, 4) for s in members[g]] for g in groups},
        },
    )
    write_study(report, a.out, markdown(report))
    return report


if __name__ == "__main__":
    main()
