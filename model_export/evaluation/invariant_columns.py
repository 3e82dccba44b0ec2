"""The shipped seed ensemble against the same ensemble without the columns that move most
between the design families and rigs it is fitted on.

    python -m model_export.evaluation.invariant_columns [--shards N]

A column of the feature whose class means differ from one design family or rig to the next
describes the family, not the garment: on a family the model never saw, it moves again, in a
direction nothing fitted foresaw. Here, on the same features and the same leave-one-group-out
split (`bundles.wide.family_groups`), the shipped five seeds (the reference) against the same
five seeds fitted on the columns that remain once the `DROP` shares with the largest shift are
dropped. A column's shift is measured on the fit's own rows only, never on the held-out group:
the rows' domains are their (design family with its solver, rig) pairs; for each class, the
variance over the domains of the column's standardised mean in each, averaged over the classes,
relative to the column's variance within the domains. The rule is `model_variants.adopt`'s,
fixed before the run, with the shipped ensemble as the reference: a variant replaces it only if
its mean held-out accuracy is at least `MIN_GAIN` above and it is no more than
`MAX_GROUP_LOSS` below on any group. The foreign meshes reach nothing here.
Writes reports/invariant_columns.{json,md}.
"""

from __future__ import annotations

import time
from functools import partial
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
from model_export.datasets.wide_set import family_of
from model_export.evaluation.model_variants import (
    rule_text,
    score_variants,
    study_intro,
    study_report,
    variant_rows,
)

SHIPPED = f"MLP seed ensemble, {ENSEMBLE_SEEDS} seeds (shipped)"
DESCRIPTORS = ("size", "fpfh")
DROP = (0.1, 0.25, 0.5)
VARIANTS = {SHIPPED: 0.0} | {f"without the {q:.0%} of columns that shift most": q for q in DROP}


def column_shift(x: np.ndarray, labels: np.ndarray, domains: np.ndarray) -> np.ndarray:
    """(d,) each column's shift between `domains`: for each class, the variance over the
    domains of the column's mean in each (standardised by the column's overall spread),
    averaged over the classes, over the mean variance within the (class, domain) cells."""
    z = (x - x.mean(axis=0)) / np.maximum(x.std(axis=0), 1e-12)
    between, within = [], []
    for c in np.unique(labels):
        cells = [z[(labels == c) & (domains == d)] for d in np.unique(domains)]
        cells = [cell for cell in cells if len(cell) >= 2]
        if len(cells) < 2:
            continue
        between.append(np.var([cell.mean(axis=0) for cell in cells], axis=0))
        within.append(np.mean([cell.var(axis=0) for cell in cells], axis=0))
    if not between:
        return np.zeros(x.shape[1])
    return np.mean(between, axis=0) / np.maximum(np.mean(within, axis=0), 1e-12)


def kept_columns(x: np.ndarray, labels: np.ndarray, domains: np.ndarray, drop: float
                 ) -> np.ndarray:  # fmt: skip
    """The columns kept, in their order: all but the `drop` share that shift most."""
    shift = column_shift(x, labels, domains)
    n_drop = int(round(drop * x.shape[1]))
    dropped = np.argsort(-shift, kind="stable")[:n_drop]
    return np.setdiff1d(np.arange(x.shape[1]), dropped)


def shift_summary(x: np.ndarray, labels: np.ndarray, domains: np.ndarray, top: int = 60
                  ) -> dict[str, Any]:  # fmt: skip
    """The shifts over every row (for the report only; no fit uses them): their median and
    quartiles, and how many of the `top` largest are each part's (encoder, then descriptors)."""
    shift = column_shift(x, labels, domains)
    largest = np.argsort(-shift, kind="stable")[:top]
    names = ["encoder", *DESCRIPTORS]
    return {
        "quartiles": [round(float(q), 4) for q in np.quantile(shift, [0.25, 0.5, 0.75])],
        f"largest_{top}_by_part": {
            n: int(((largest >= c.start) & (largest < c.stop)).sum())
            for n, c in zip(names, part_slices(DESCRIPTORS), strict=True)
        },
    }


def _held_out(name: str, x: np.ndarray, labels: np.ndarray, held: np.ndarray,
              domains: np.ndarray) -> float:  # fmt: skip
    """Held-out accuracy of the variant fitted on the rest (its columns chosen on the rest)."""
    keep = kept_columns(x[~held], labels[~held], domains[~held], VARIANTS[name])
    model = fit_model(make_model("mlp5", 0.0), x[~held][:, keep], labels[~held])
    return float((model.predict(x[held][:, keep]) == labels[held]).mean())


def markdown(report: dict[str, Any]) -> str:
    lines = [
        *study_intro(
            report,
            "The shipped seed ensemble against fits without the columns that shift most",
            "invariant_columns",
        ),
        "The shifts over every capture (the report's alone; each fit measures its own): "
        f"quartiles {', '.join(f'{q:.3f}' for q in report['shift_on_all']['quartiles'])}; "
        "of the 60 largest, "
        + ", ".join(f"{n} {k}" for n, k in report["shift_on_all"]["largest_60_by_part"].items())
        + ".",
        "",
        rule_text(report, "ensemble's columns"),
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/invariant_columns.json"))
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    started = time.perf_counter()
    features, tags, prep, labels, groups = study_features(a)
    featured = time.perf_counter()
    x = features[:, columns(DESCRIPTORS)]
    domains = np.char.add(np.char.add(family_of(tags), "|"), tags["rig"].astype(str))
    held_out = partial(_held_out, domains=domains)
    rows = variant_rows(score_variants(held_out, list(VARIANTS), x, labels, groups, a.workers))
    report = study_report(rows, x, labels, prep, SHIPPED, time.perf_counter() - featured,
                          featured - started, drop=list(DROP),
                          shift_on_all=shift_summary(x, labels, domains))  # fmt: skip
    write_study(report, a.out, markdown(report))
    return report


if __name__ == "__main__":
    main()
