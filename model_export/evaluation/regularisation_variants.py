"""The shipped seed ensemble against the same ensemble fitted on corrupted copies of its rows.

    python -m model_export.evaluation.regularisation_variants [--shards N]

A design family the model never saw may move some of the feature's columns more than others
(another rig's noise in the FPFH histograms of the fused surface, another drape in the
encoder's). An MLP fitted on clean rows may lean on a few columns that happen to separate the
families it saw; fitted on copies of its rows with columns corrupted, it must spread its weight.
Here, on the same features and the same leave-one-group-out split
(`bundles.wide.family_groups`), the shipped five seeds (the reference) against the same five
seeds fitted on the standardised rows and `COPIES` corrupted copies of each:

- column dropout: each column of a copy zeroed (the training mean) with probability
  `DROP_RATE`, the rest scaled by 1 / (1 - `DROP_RATE`);
- block dropout: one of the feature's three parts (the encoder's 512 columns, size, FPFH) of
  each copy zeroed, drawn at random, so that no part alone must decide;
- Gaussian noise of `NOISE_SD` standard deviations added to every column of a copy.

The copies are drawn once, seeded, before the fit; every member sees the same rows. The
MLPs' early stopping then holds out a tenth of the corrupted rows as well (copies of a row can
fall on both sides, which lets them train a little longer than on clean rows). Only the fit
changes: a chosen variant would serve the same kind of model. The rule is
`model_variants.adopt`'s, fixed before the run, with the shipped ensemble as the reference: a
variant replaces it only if its mean held-out accuracy is at least `MIN_GAIN` above and it is
no more than `MAX_GROUP_LOSS` below on any group. The foreign meshes reach nothing here.
Writes reports/regularisation_variants.{json,md}.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.wide import (
    ENSEMBLE_SEEDS,
    columns,
    fit_model,
    make_model,
    part_slices,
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

SHIPPED = f"MLP seed ensemble, {ENSEMBLE_SEEDS} seeds (shipped)"
DESCRIPTORS = ("size", "fpfh")
COPIES = 2
DROP_RATE = 0.2
NOISE_SD = 0.3
SEED = 0
VARIANTS = {
    SHIPPED: None,
    f"+ {COPIES} copies with column dropout ({DROP_RATE:g})": "columns",
    f"+ {COPIES} copies with one part dropped (encoder, size or FPFH)": "blocks",
    f"+ {COPIES} copies with Gaussian noise ({NOISE_SD:g} sd)": "noise",
}


def parts() -> list[slice]:
    """The column ranges of the feature's parts: the encoder's, then each descriptor's."""
    return part_slices(DESCRIPTORS)


def corrupted(z: np.ndarray, kind: str, copies: int = COPIES, seed: int = SEED) -> np.ndarray:
    """(copies * n, d) corrupted copies of the standardised rows `z` (n, d), as named."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(copies):
        if kind == "columns":
            out.append(z * (rng.random(z.shape) >= DROP_RATE) / (1.0 - DROP_RATE))
        elif kind == "blocks":
            keep = np.ones_like(z)
            which = rng.integers(0, len(parts()), len(z))
            for k, cols in enumerate(parts()):
                keep[which == k, cols] = 0.0
            out.append(z * keep)
        elif kind == "noise":
            out.append(z + rng.normal(0.0, NOISE_SD, z.shape))
        else:
            raise ValueError(f"unknown corruption {kind!r}")
    return np.concatenate(out).astype(z.dtype)


def fit_variant(name: str, x: np.ndarray, labels: np.ndarray) -> Any:
    """The shipped recipe (scaler + seed ensemble) fitted on (x, labels), its ensemble on the
    standardised rows and, for a variant, their corrupted copies."""
    kind = VARIANTS[name]
    model = make_model("mlp5", 0.0)
    if kind is None:
        return fit_model(model, x, labels)
    scaler, ensemble = model.steps[0][1], model.steps[-1][1]
    z = scaler.fit_transform(x)
    ensemble.fit(np.concatenate([z, corrupted(z, kind)]), np.tile(labels, COPIES + 1))
    return model


def _held_out(name: str, x: np.ndarray, labels: np.ndarray, held: np.ndarray) -> float:
    """Held-out accuracy of the variant fitted on the rest."""
    model = fit_variant(name, x[~held], labels[~held])
    return float((model.predict(x[held]) == labels[held]).mean())


def markdown(report: dict[str, Any]) -> str:
    lines = [
        *study_intro(
            report,
            "The shipped seed ensemble against fits on corrupted rows",
            "regularisation_variants",
        ),  # fmt: skip
        rule_text(report, "ensemble's fit"),
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/regularisation_variants.json"))
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    started = time.perf_counter()
    features, _, prep, labels, groups = study_features(a)
    featured = time.perf_counter()
    x = features[:, columns(DESCRIPTORS)]
    rows = variant_rows(score_variants(_held_out, list(VARIANTS), x, labels, groups, a.workers))
    report = study_report(rows, x, labels, prep, SHIPPED, time.perf_counter() - featured,
                          featured - started, copies=COPIES, drop_rate=DROP_RATE,
                          noise_sd=NOISE_SD)  # fmt: skip
    write_study(report, a.out, markdown(report))
    return report


if __name__ == "__main__":
    main()
