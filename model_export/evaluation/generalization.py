"""The cross-design benchmark: fitted on the product's own garments, tried on garments it never saw.

    python -m model_export.evaluation.generalization [--reduced] [--workers 2]

Every method is fitted on the ``train`` source only (`model_export.evaluation.sources`): our
encoder's features, pooled FPFH and a random-weights encoder, each with the shipped SVM recipe
(`model_export.bundles.svm.fit_svm`, C by item-grouped CV on the training items), and the
per-view depth CNN with a majority vote. The shipped default bundle (fitted on the replicas and
the garment sets) is tried as it is. All are scored on every other source, per class, with the
gap to the in-distribution score. Writes reports/generalization.{json,md} and one confusion
figure per source. The foreign sources rest on third-party meshes read from
``../shared/foreign-garments`` at run time; they are never fitted on or chosen on.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.features import encoder_features
from model_export.bundles.svm import fit_svm
from model_export.evaluation.baselines import fpfh_descriptor, random_encoder_features
from model_export.evaluation.calibration import expected_calibration_error
from model_export.evaluation.depth_cnn import DepthCnnSettings, train_cnn, vote
from model_export.evaluation.protocol import ProtocolResult, score_folds
from model_export.evaluation.report import METHODS, plot_confusions
from model_export.evaluation.sources import SOURCES, Entry, Sizes, build, cases
from model_export.garments.hanging import GARMENT_CLASSES
from service.bundle import Bundle, load_bundle
from service.pipeline.classifier import GarmentClassifier

REDUCED = Sizes(train_items_per_class=2, test_items_per_class=1, configs_per_item=1,
                foreign_seeds=1, n_views=12)  # fmt: skip
TEST_SOURCES = tuple(s for s in SOURCES if s != "train")
SVM_METHODS = ("ours", "fpfh", "random_encoder")
ORDER = ("ours_bundle", *SVM_METHODS, "depth_cnn")


def _features(method: str, entries: list[Entry], bundle: Bundle) -> np.ndarray:
    clouds = [e.cloud for e in entries]
    if method == "fpfh":
        return np.stack([fpfh_descriptor(c) for c in clouds])
    if method == "random_encoder":
        return random_encoder_features(clouds, bundle.preprocessing, seed=0)
    return encoder_features(clouds, bundle.encoder, bundle.preprocessing)


def fit_methods(train: list[Entry], bundle: Bundle, cnn: DepthCnnSettings) -> dict[str, Any]:
    """Every method fitted on the training entries; nothing else reaches a fit."""
    if any(e.case.source != "train" for e in train):
        raise ValueError("only the train source may be fitted on")
    labels = np.array([e.case.label for e in train])
    items = np.array([e.case.item for e in train])
    models: dict[str, Any] = {}
    for method in SVM_METHODS:
        fit = fit_svm(_features(method, train, bundle), labels, items)
        models[method] = GarmentClassifier(fit.estimator, GARMENT_CLASSES)
    index = np.array([GARMENT_CLASSES.index(c) for c in labels])
    models["depth_cnn"] = train_cnn([e.views for e in train], index, len(GARMENT_CLASSES), cnn)
    return models


def predict(
    method: str,
    model: Any,
    entries: list[Entry],
    bundle: Bundle,
    stride: int,
    features: dict[str, np.ndarray],
) -> tuple:
    """(S,) predicted class names and (S, C) probabilities (None for the CNN's votes).

    `features` caches each feature kind of these entries: the shipped bundle and our fitted
    SVM read the same encoder features."""
    if method == "depth_cnn":
        votes = [vote(model, e.views, stride) for e in entries]
        return np.array([GARMENT_CLASSES[v] for v in votes]), None
    classifier = bundle.classifier if method == "ours_bundle" else model
    kind = "ours" if method == "ours_bundle" else method
    if kind not in features:
        features[kind] = _features(kind, entries, bundle)
    proba = classifier.probabilities(features[kind])
    return np.array(classifier.classes)[proba.argmax(1)], proba


def _summary(r: ProtocolResult, labels: np.ndarray) -> dict[str, Any]:
    return {
        "overall": round(r.overall, 4),
        "per_class": {c: round(v, 4) for c, v in r.per_class.items() if (labels == c).any()},
        "configurations": int(len(labels)),
        "confusion": np.round(r.confusion, 4).tolist(),
    }


def evaluate(entries: list[Entry], bundle: Bundle, cnn: DepthCnnSettings,
             figures: Path) -> dict[str, Any]:  # fmt: skip
    """Fit on train, score every method on every other source."""
    train = [e for e in entries if e.case.source == "train"]
    models = fit_methods(train, bundle, cnn)
    models["ours_bundle"] = None
    order = ORDER
    results: dict[str, dict[str, Any]] = {}
    for source in TEST_SOURCES:
        part = [e for e in entries if e.case.source == source]
        if not part:
            continue
        labels = np.array([e.case.label for e in part])
        scored: dict[str, ProtocolResult] = {}
        features: dict[str, np.ndarray] = {}
        results[source] = {}
        for method in order:
            pred, proba = predict(method, models[method], part, bundle, cnn.test_views_stride,
                                  features)  # fmt: skip
            scored[method] = score_folds(GARMENT_CLASSES, [labels], [pred])
            results[source][method] = _summary(scored[method], labels)
            if proba is not None:
                truth = np.array([GARMENT_CLASSES.index(c) for c in labels])
                ece = expected_calibration_error(proba, truth)[0]
                results[source][method]["ece"] = round(ece, 4)
                results[source][method]["mean_top_probability"] = round(
                    float(proba.max(1).mean()), 4
                )
        counts = {c: int((labels == c).sum()) for c in GARMENT_CLASSES}
        results[source]["_meta"] = {
            "items": len({e.case.item for e in part}),
            "cameras": sorted({e.camera for e in part}),
            "per_class_configurations": counts,
        }
        plot_confusions(source, scored, figures / f"generalization_{source}.png",
                        title=f"{source}: fitted on the product's own garments only")  # fmt: skip
    in_dist = results.pop("in_distribution")
    for by_method in results.values():
        for method in order:
            gap = in_dist[method]["overall"] - by_method[method]["overall"]
            by_method[method]["gap"] = round(gap, 4)
    trained = {"configurations": len(train), "items": len({e.case.item for e in train})}
    return {"in_distribution": in_dist, "sources": results, "train": trained}


def markdown(report: dict[str, Any]) -> str:
    order = ORDER
    lines = [
        "# Cross-design benchmark: garments the models never saw",
        "",
        "**All data synthetic** (no garment data can be downloaded here): the training source is "
        "the product's own generator (sewn flat patterns, our XPBD cloth, our Kinect-v1-like rig); "
        "`foreign_meshes*` rest on eight third-party garment meshes (MakeHuman CC0, DiffCloth MIT, "
        "EquiBot MIT) read from `../shared/foreign-garments` at run time, hung by our solver: "
        "test only, never fitted on or chosen on. `second_rig*` are seen by other cameras and "
        "mounts (`model_export/sensor/profiles.py`).",
        "",
        f"Run: `{report['command']}` ({report['seconds']:.0f} s on {report['cores']} cores). "
        f"Training: {report['train']['configurations']} captures of {report['train']['items']} "
        "items. `ours_bundle` is the committed default bundle as shipped (its SVM fitted on the "
        "replicas and garment sets); every other method is fitted on the training source only.",
        "",
        "| method | in-distribution | " + " | ".join(report["sources"]) + " |",
        "|---|---|" + "---|" * len(report["sources"]),
    ]
    for m in order:
        cells = [f"{report['in_distribution'][m]['overall']:.2f}"]
        cells += [
            f"{v[m]['overall']:.2f} (gap {v[m]['gap']:+.2f})" for v in report["sources"].values()
        ]
        lines.append(f"| {METHODS[m]} | " + " | ".join(cells) + " |")
    lines += ["", "## Per class (accuracy; captures per class in brackets)", ""]
    for source, v in {"in_distribution": report["in_distribution"], **report["sources"]}.items():
        meta = v.get("_meta", {})
        counts = meta.get("per_class_configurations", {})
        head = " | ".join(f"{c} [{counts.get(c, '?')}]" for c in GARMENT_CLASSES)
        lines += [f"### {source}", "", f"| method | {head} |", "|---|" + "---|" * 5]
        for m in order:
            per = v[m]["per_class"]
            lines.append(f"| {METHODS[m]} | " + " | ".join(
                f"{per[c]:.2f}" if c in per else "-" for c in GARMENT_CLASSES) + " |")  # fmt: skip
        if "ece" in v["ours_bundle"]:
            shipped = v["ours_bundle"]
            lines += ["", f"Shipped bundle: ECE {shipped['ece']:.3f}, mean top probability "
                      f"{shipped['mean_top_probability']:.2f}."]  # fmt: skip
        if source != "in_distribution":
            lines += ["", f"![{source}](figures/generalization_{source}.png)"]
        lines.append("")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    for var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--reduced", action="store_true", help="the CI mode: a few garments a source")
    ap.add_argument("--bundle", type=Path, default=Path("bundles/default"))
    ap.add_argument("--cache", type=Path, default=Path("data/cache/generalization"))
    ap.add_argument("--reports", type=Path, default=Path("reports"))
    ap.add_argument("--foreign", type=Path, help="folder of the foreign meshes (default shared/)")
    ap.add_argument("--workers", type=int, default=2)
    argv = sys.argv[1:] if argv is None else argv
    a = ap.parse_args(argv)
    started = time.perf_counter()
    bundle = load_bundle(a.bundle, threads=1)
    if bundle.classes != GARMENT_CLASSES:
        raise SystemExit(f"the bundle's classes {bundle.classes} are not {GARMENT_CLASSES}")
    sizes = REDUCED if a.reduced else Sizes()
    entries = build(cases(sizes, a.foreign), bundle.preprocessing, a.cache, a.workers, a.foreign)
    cnn = DepthCnnSettings(epochs=1 if a.reduced else 4)
    report = evaluate(entries, bundle, cnn, a.reports / "figures")
    report["command"] = " ".join(["python -m model_export.evaluation.generalization", *argv])
    report["seconds"] = time.perf_counter() - started
    report["cores"] = os.cpu_count()
    report["sizes"] = asdict(sizes)
    a.reports.mkdir(parents=True, exist_ok=True)
    (a.reports / "generalization.json").write_text(json.dumps(report, indent=1) + "\n")
    (a.reports / "generalization.md").write_text(markdown(report))
    for name, v in {"in_distribution": report["in_distribution"], **report["sources"]}.items():
        print(
            f"  {name}: "
            + ", ".join(
                f"{m} {v[m]['overall']:.2f}"
                for m in ("ours_bundle", "ours", "fpfh", "random_encoder", "depth_cnn")
            )
        )
    return report


if __name__ == "__main__":
    main()
