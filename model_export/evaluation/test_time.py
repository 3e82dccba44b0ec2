"""Test-time sampling, judged on design families held out.

    python -m model_export.evaluation.test_time [--shards N]

The encoder sees 1,024 points drawn from the fused cloud. Averaging its feature over several
draws (`Preprocessing.test_time_samples`), each turned by a share of a turn about the vertical
(`test_time_turns`: the yaw of a garment in the gripper is arbitrary, and the network was
pretrained with random yaws), takes the sampling's noise out of the feature. Scored as
`model_export.bundles.wide` chooses the default bundle: every stored wide-set cloud, the
encoder of `bundles/paper` run by the service's own `flow.encoder_feature`, the size and FPFH
descriptors as cached, logistic regressions left to right over the default bundle's C and its
neighbours, leave one wide-set group out (each design family with its solver, each rig). No
foreign capture is read. Writes reports/test_time.json and reports/test_time.md.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.wide import (
    TEST_TIME_CACHE,
    Candidate,
    held_out_accuracy,
    study_parser,
    test_time_features,
    wide_features,
    write_study,
)
from model_export.datasets.wide_set import family_groups
from service.pipeline.encoder import FEATURE_DIM

# name: (draws, turned)
VARIANTS: dict[str, tuple[int, bool]] = {
    "one draw (the paper bundle; the default until 2026-12-18)": (1, False),
    "4 draws": (4, False),
    "4 draws, turned": (4, True),
}
C_VALUES = (0.01, 0.03, 0.1)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/test_time.json"))
    ap.add_argument("--test-time-cache", type=Path, default=TEST_TIME_CACHE)
    a = ap.parse_args(argv)
    started = time.perf_counter()
    encoder = a.encoder_bundle / "encoder.onnx"
    cached, tags, prep = wide_features(a.wide, encoder, a.cache, 2, a.shards,
                                       prep_bundle=a.encoder_bundle)  # fmt: skip
    labels = tags["label"].astype(str)
    groups = {k: g for k, g in family_groups(tags).items() if g.any() and not g.all()}
    descriptors = cached[:, FEATURE_DIM:]
    rows: list[dict[str, Any]] = []
    for name, (draws, turned) in VARIANTS.items():
        t = time.perf_counter()
        encoded = test_time_features(a.wide, encoder, prep, draws, turned,
                                     a.test_time_cache, a.shards)  # fmt: skip
        if draws == 1 and not np.array_equal(encoded, cached[:, :FEATURE_DIM]):
            raise AssertionError("one draw must give the cached features' very bits")
        features = np.concatenate([encoded, descriptors], 1)
        scores = {}
        recipes = [("encoder alone", Candidate((), "logreg", 0.03))]
        recipes += [(f"encoder + size + FPFH, C = {c:g}", Candidate(("size", "fpfh"), "logreg", c))
                    for c in C_VALUES]  # fmt: skip
        for recipe, candidate in recipes:
            acc = held_out_accuracy(features, labels, groups, candidate)
            scores[recipe] = {"mean": round(float(np.mean(list(acc.values()))), 4),
                              "held_out": {k: round(v, 4) for k, v in acc.items()}}  # fmt: skip
            print(f"  {name:24s} {recipe:32s} mean held-out {scores[recipe]['mean']:.3f}",
                  flush=True)  # fmt: skip
        rows.append({"variant": name, "draws": draws, "turned": turned, "recipes": scores,
                     "seconds": round(time.perf_counter() - t, 1)})  # fmt: skip
    report = {"selection": "leave one wide-set group out, mean accuracy (as bundles.wide)",
              "captures": int(len(labels)), "encoder": str(encoder), "variants": rows,
              "seconds": round(time.perf_counter() - started, 1)}  # fmt: skip
    write_study(report, a.out, markdown(report))
    return report


def markdown(report: dict[str, Any]) -> str:
    rows = report["variants"]
    recipes = list(rows[0]["recipes"])
    groups = list(rows[0]["recipes"][recipes[0]]["held_out"])
    lines = [
        "# Test-time sampling, judged on design families held out",
        "",
        "**Synthetic data, CPU.** Measured by `python -m model_export.evaluation.test_time` "
        f"({report['seconds']:.0f} s on 2 CPU cores). The encoder of `bundles/paper` on every "
        f"stored wide-set cloud ({report['captures']:,} captures), its feature averaged over "
        "several draws of 1,024 points (`Preprocessing.test_time_samples`; *turned*: the i-th "
        "draw turned by i / n of a turn about the vertical); logistic regressions, leave one "
        "wide-set group out, the mean over the groups. No foreign capture is read.",
        "",
        "| variant | " + " | ".join(recipes) + " |",
        "|---|" + "---|" * len(recipes),
    ]
    for r in rows:
        cells = [f"{r['recipes'][k]['mean']:.3f}" for k in recipes]
        lines.append(f"| {r['variant']} | " + " | ".join(cells) + " |")
    key = recipes[2] if len(recipes) > 2 else recipes[0]
    lines += ["", f"Per held-out group ({key}):", "",
              "| group | " + " | ".join(r["variant"] for r in rows) + " |",
              "|---|" + "---|" * len(rows)]  # fmt: skip
    for g in groups:
        cells = [f"{r['recipes'][key]['held_out'][g]:.3f}" for r in rows]
        lines.append(f"| {g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
