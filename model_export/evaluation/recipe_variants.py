"""Variants of the default recipe tried beside the bundle builder's grid, scored the same way.

    python -m model_export.evaluation.recipe_variants [--shards N]

Leave one wide-set group out (`bundles.wide.family_groups`), mean accuracy over the held-out
groups, as `model_export.bundles.wide` chooses the default bundle:
- the concatenation (encoder + size + FPFH, logistic regression) beyond the grid's largest C;
- an ensemble: the mean of the probabilities of a logistic regression on the encoder's feature
  and one on the descriptors alone, each with its own C.
Writes reports/recipe_variants.json; the README quotes it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.wide import (
    Candidate,
    columns,
    held_out_accuracy,
    make_model,
    study_parser,
    wide_features,
    write_study,
)
from model_export.datasets.wide_set import family_groups

LARGER_C = (0.1, 0.3)
ENSEMBLE_C = ((0.03, 0.03), (0.01, 0.1), (0.03, 0.3))


def ensemble_accuracy(features: np.ndarray, labels: np.ndarray, groups: dict[str, np.ndarray],
                      c_encoder: float, c_descriptors: float) -> dict[str, float]:  # fmt: skip
    """Held-out accuracy of the mean of the two logistic regressions' probabilities."""
    xe = features[:, columns(())]
    xd = features[:, columns(("size", "fpfh"), encoder=False)]
    out = {}
    for name, g in groups.items():
        me = make_model("logreg", c_encoder).fit(xe[~g], labels[~g])
        md = make_model("logreg", c_descriptors).fit(xd[~g], labels[~g])
        proba = 0.5 * me.predict_proba(xe[g]) + 0.5 * md.predict_proba(xd[g])
        out[name] = float((me.classes_[proba.argmax(1)] == labels[g]).mean())
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    a = study_parser(__doc__, Path("reports/recipe_variants.json")).parse_args(argv)
    features, tags, _ = wide_features(a.wide, a.encoder_bundle / "encoder.onnx", a.cache, 2,
                                      a.shards)  # fmt: skip
    labels = tags["label"].astype(str)
    groups = {k: g for k, g in family_groups(tags).items() if g.any() and not g.all()}
    rows: list[dict[str, Any]] = []
    for c in LARGER_C:
        acc = held_out_accuracy(features, labels, groups, Candidate(("size", "fpfh"), "logreg", c))
        rows.append({"variant": f"encoder+size+fpfh logreg C={c:g}", "held_out": acc})
    for ce, cd in ENSEMBLE_C:
        acc = ensemble_accuracy(features, labels, groups, ce, cd)
        rows.append({"variant": f"mean of logreg(encoder, C={ce:g}) and logreg(size+fpfh, "
                     f"C={cd:g})", "held_out": acc})  # fmt: skip
    for r in rows:
        r["mean"] = round(float(np.mean(list(r["held_out"].values()))), 4)
        r["held_out"] = {k: round(v, 4) for k, v in r["held_out"].items()}
        print(f"  {r['variant']:64s} mean held-out {r['mean']:.3f}", flush=True)
    report = {"selection": "leave one wide-set group out, mean accuracy (as bundles.wide)",
              "variants": rows}  # fmt: skip
    write_study(report, a.out)
    return report


if __name__ == "__main__":
    main()
