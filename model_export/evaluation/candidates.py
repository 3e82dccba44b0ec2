"""Candidate bundles side by side on the cross-design benchmark's test sources: TEST ONLY.

    python -m model_export.evaluation.candidates NAME=FOLDER [NAME=FOLDER ...]

A candidate chosen on the product's own data (held-out families; `bundles.wide`,
`evaluation.mlp_variants`) is fitted into a bundle of its own; this scores it beside the shipped
one on the captures of `evaluation.sources` (cached by `evaluation.generalization`, built here
where missing): accuracy overall and per class, ECE and the mean top probability, per source.
Nothing here fits or chooses: the figures are reported, the choice was made before. The bundles
must share the encoder file and the preprocessing, so that one feature matrix serves all of
them. Writes reports/candidates.{json,md}.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.scoring import expected_calibration_error
from model_export.bundles.wide import columns, write_study
from model_export.evaluation.generalization import FULL, TEST_SOURCES, _features
from model_export.evaluation.sources import Entry, build, cases
from model_export.garments.hanging import GARMENT_CLASSES
from service.bundle import Bundle, load_bundle


def score(bundles: dict[str, Bundle], entries: list[Entry]) -> dict[str, dict[str, Any]]:
    """Per bundle and test source: accuracy, per-class accuracy, ECE, mean top probability."""
    first = next(iter(bundles.values()))
    for name, b in bundles.items():
        same_encoder = (
            b.manifest["files"]["encoder.onnx"] == first.manifest["files"]["encoder.onnx"]
        )
        if b.preprocessing != first.preprocessing or not same_encoder:
            raise ValueError(f"{name} does not share the first bundle's encoder and preprocessing")
    test = [e for e in entries if e.case.source in TEST_SOURCES]
    if not test:
        raise ValueError("no capture of a test source to score")
    x = _features("full", test, first)[:, columns(first.preprocessing.descriptors)]
    source = np.array([e.case.source for e in test])
    label = np.array([e.case.label for e in test])
    out: dict[str, dict[str, Any]] = {}
    for name, b in bundles.items():
        proba = b.classifier.probabilities(x)
        predicted = np.array(b.classifier.classes)[proba.argmax(1)]
        truth = np.array([b.classifier.classes.index(c) for c in label])
        rows = {}
        for s in dict.fromkeys(source):
            m = source == s
            rows[s] = {
                "overall": round(float((predicted[m] == label[m]).mean()), 4),
                "per_class": {
                    c: round(float((predicted[m & (label == c)] == c).mean()), 4)
                    for c in GARMENT_CLASSES
                    if (m & (label == c)).any()
                },  # fmt: skip
                "ece": round(expected_calibration_error(proba[m], truth[m])[0], 4),
                "mean_top": round(float(proba[m].max(1).mean()), 4),
                "captures": int(m.sum()),
            }
        out[name] = rows
    return out


def markdown(report: dict[str, Any]) -> str:
    names = list(report["scores"])
    sources = list(report["scores"][names[0]])
    lines = [
        "# Candidate bundles on the cross-design benchmark (test only)",
        "",
        "**All data synthetic**; the `foreign_meshes*` sources rest on third-party meshes, hung by "
        "our solver: they were not fitted on and chose nothing here. Run: `"
        + report["command"]
        + f"` ({report['seconds']:.0f} s on 2 cores, captures cached).",
        "",
        *(
            f"- `{n}`: {report['bundles'][n]['folder']}: {report['bundles'][n]['what']}"
            for n in names
        ),  # fmt: skip
        "",
        "Accuracy (ECE; mean top probability):",
        "",
        "| bundle | " + " | ".join(sources) + " |",
        "|---|" + "---|" * len(sources),
    ]
    for n in names:
        cells = [f"{v['overall']:.3f} ({v['ece']:.3f}; {v['mean_top']:.2f})"
                 for v in (report["scores"][n][s] for s in sources)]  # fmt: skip
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    for s in sources:
        classes = list(report["scores"][names[0]][s]["per_class"])
        lines += ["", f"Per class, {s}:", "", "| bundle | " + " | ".join(classes) + " |",
                  "|---|" + "---|" * len(classes)]  # fmt: skip
        for n in names:
            per = report["scores"][n][s]["per_class"]
            lines.append(f"| {n} | " + " | ".join(f"{per[c]:.2f}" for c in classes) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("bundles", nargs="+", metavar="NAME=FOLDER")
    ap.add_argument("--paper-bundle", type=Path, default=Path("bundles/paper"))
    ap.add_argument("--cache", type=Path, default=Path("data/cache/generalization"))
    ap.add_argument("--foreign", type=Path, help="folder of the foreign meshes (default shared/)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("reports/candidates.json"))
    a = ap.parse_args(argv)
    started = time.perf_counter()
    folders = dict(spec.split("=", 1) for spec in a.bundles)
    bundles = {n: load_bundle(Path(f), threads=2) for n, f in folders.items()}
    paper = load_bundle(a.paper_bundle, threads=1)
    entries = build(cases(FULL, a.foreign), paper.preprocessing, a.cache, a.workers, a.foreign)
    scores = score(bundles, entries)
    report: dict[str, Any] = {
        "command": " ".join(["python -m model_export.evaluation.candidates", *a.bundles]),
        "bundles": {
            n: {"folder": f, "what": bundles[n].manifest["provenance"]["what"]}
            for n, f in folders.items()
        },  # fmt: skip
        "scores": scores,
        "seconds": round(time.perf_counter() - started, 1),
    }
    write_study(report, a.out, markdown(report))
    for n, rows in scores.items():
        print(f"  {n}: " + ", ".join(f"{s} {v['overall']:.3f}" for s, v in rows.items()))
    return report


if __name__ == "__main__":
    main()
