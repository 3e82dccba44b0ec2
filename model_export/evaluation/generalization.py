"""The cross-design benchmark: fitted on the product's own garments, tried on garments it never saw.

    python -m model_export.evaluation.generalization [--reduced] [--workers 2]

Three kinds of model are scored on every test source, per class, with the gap to the
in-distribution score:

- the two committed bundles as they are: ``default_bundle`` (`model_export.bundles.wide`:
  encoder + descriptors, fitted on the wide training set, chosen leaving families out) and
  ``paper_bundle`` (the paper's configuration, fitted on the replicas and garment sets);
- the default's recipe fitted on the wide set with fewer inputs: the encoder alone
  (``wide_encoder``) and the size and FPFH descriptors alone (``wide_fpfh_size``, the best
  baseline there);
- fitted on the ``train`` source only (`model_export.evaluation.sources`, the product's
  original generator): our encoder's features, pooled FPFH and a random-weights encoder, each
  with the paper bundle's SVM recipe (`model_export.bundles.svm.fit_svm`), and the per-view
  depth CNN with a majority vote. Writes reports/generalization.{json,md} and one confusion
figure per source. The foreign sources rest on third-party meshes read from
``../shared/foreign-garments`` at run time; they are never fitted on or chosen on.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.features import encoder_features
from model_export.bundles.scoring import ece_noise_floor, expected_calibration_error
from model_export.bundles.svm import fit_svm
from model_export.bundles.wide import (
    FEATURE_CACHE,
    WIDE_ROOT,
    Candidate,
    columns,
    fit_recipe,
    wide_features,
)
from model_export.datasets.wide_set import family_groups
from model_export.evaluation.baselines import random_encoder_features
from model_export.evaluation.calibration import Calibration, plot_reliability
from model_export.evaluation.depth_cnn import DepthCnnSettings, train_cnn, vote
from model_export.evaluation.protocol import ProtocolResult, score_folds
from model_export.evaluation.report import METHODS, plot_confusions
from model_export.evaluation.sources import SOURCES, Entry, Sizes, build, cases
from model_export.garments.hanging import GARMENT_CLASSES
from service.bundle import Bundle, load_bundle
from service.pipeline.classifier import GarmentClassifier
from service.pipeline.descriptors import DESCRIPTORS, fpfh_descriptor

# Eight hangings of each third-party mesh and grasp (128 captures a foreign source): at 64 the
# ECE that chance alone gives a perfectly calibrated model is about 0.09.
FULL = Sizes(foreign_seeds=8)
REDUCED = Sizes(train_items_per_class=2, test_items_per_class=1, configs_per_item=1,
                foreign_seeds=1, n_views=12)  # fmt: skip
TEST_SOURCES = tuple(s for s in SOURCES if s != "train")
SVM_METHODS = ("ours", "fpfh", "random_encoder")
BUNDLE_METHODS = ("default_bundle", "paper_bundle")
WIDE_METHODS = {"wide_encoder": ((), True), "wide_fpfh_size": (("size", "fpfh"), False)}
ORDER = (*BUNDLE_METHODS, *WIDE_METHODS, *SVM_METHODS, "depth_cnn")
REDUCED_WIDE_SHARDS = 2
COVERAGE_THRESHOLDS = (0.0, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)


def _features(method: str, entries: list[Entry], bundle: Bundle) -> np.ndarray:
    clouds = [e.cloud for e in entries]
    if method == "fpfh":
        return np.stack([fpfh_descriptor(c) for c in clouds])
    if method == "random_encoder":
        return random_encoder_features(clouds, bundle.preprocessing, seed=0)
    if method == "full":  # the encoder's and every descriptor, as the default bundle computes
        prep = replace(bundle.preprocessing, descriptors=DESCRIPTORS)
        return encoder_features(clouds, bundle.encoder, prep)
    return encoder_features(clouds, bundle.encoder, bundle.preprocessing)


def fit_wide(features: np.ndarray, tags: dict[str, np.ndarray], recipe: Candidate,
             encoder: bool, calibration: str) -> GarmentClassifier:  # fmt: skip
    """The default bundle's recipe on wide-set features (the columns it names)."""
    if not all(str(i).startswith("wide-") for i in tags["item"]):
        raise ValueError("only the wide training set may be fitted on here")
    x = features[:, columns(recipe.descriptors, encoder)]
    labels = tags["label"].astype(str)
    estimator = fit_recipe(x, labels, family_groups(tags), recipe, calibration,
                           tags["item"].astype(str))  # fmt: skip
    return GarmentClassifier(estimator, GARMENT_CLASSES)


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
    bundles: dict[str, Bundle],
    stride: int,
    features: dict[str, np.ndarray],
) -> tuple:
    """(S,) predicted class names and (S, C) probabilities (None for the CNN's votes).

    `features` caches each feature kind of these entries; every encoder-based method reads the
    columns it needs of one matrix (encoder, then every descriptor: `bundles.wide.columns`)."""
    if method == "depth_cnn":
        votes = [vote(model, e.views, stride) for e in entries]
        return np.array([GARMENT_CLASSES[v] for v in votes]), None
    paper = bundles["paper_bundle"]
    if method in ("fpfh", "random_encoder"):
        if method not in features:
            features[method] = _features(method, entries, paper)
        x = features[method]
    elif method == "default_bundle" and _own_features(bundles[method], paper):
        # a default bundle that averages draws (test-time sampling) or has an encoder of its
        # own (quantised) computes its own features
        if "default" not in features:
            features["default"] = _features("full", entries, bundles[method])
        x = features["default"][:, columns(bundles[method].preprocessing.descriptors)]
    else:
        if "full" not in features:
            features["full"] = _features("full", entries, paper)
        if method == "default_bundle":
            cols = columns(bundles[method].preprocessing.descriptors)
        elif method in WIDE_METHODS:
            cols = columns(*WIDE_METHODS[method])
        else:  # the paper bundle and the train-fitted SVM on the encoder alone
            cols = columns(())
        x = features["full"][:, cols]
    classifier = bundles[method].classifier if method in BUNDLE_METHODS else model
    proba = classifier.probabilities(x)
    return np.array(classifier.classes)[proba.argmax(1)], proba


def _own_features(bundle: Bundle, paper: Bundle) -> bool:
    """Whether `bundle` draws the encoder's input or encodes it otherwise than the paper
    bundle (another encoder file: the manifests' sha256 differ)."""
    mine, theirs = bundle.preprocessing, paper.preprocessing
    encoders = (bundle.manifest["files"]["encoder.onnx"], paper.manifest["files"]["encoder.onnx"])
    return encoders[0] != encoders[1] or (mine.test_time_samples, mine.test_time_turns) != (
        theirs.test_time_samples, theirs.test_time_turns)  # fmt: skip


def coverage(proba: np.ndarray, truth: np.ndarray) -> dict[str, dict[str, float | None]]:
    """Share answered and accuracy on them when answers below each threshold abstain."""
    top, right = proba.max(1), proba.argmax(1) == truth
    out = {}
    for t in COVERAGE_THRESHOLDS:
        kept = top >= t
        accuracy = round(float(right[kept].mean()), 4) if kept.any() else None
        out[f"{t:.1f}"] = {"coverage": round(float(kept.mean()), 4), "accuracy": accuracy}
    return out


def _summary(r: ProtocolResult, labels: np.ndarray) -> dict[str, Any]:
    return {
        "overall": round(r.overall, 4),
        "per_class": {c: round(v, 4) for c, v in r.per_class.items() if (labels == c).any()},
        "configurations": int(len(labels)),
        "confusion": np.round(r.confusion, 4).tolist(),
    }


def evaluate(entries: list[Entry], bundles: dict[str, Bundle], wide: tuple | None,
             cnn: DepthCnnSettings, figures: Path) -> dict[str, Any]:  # fmt: skip
    """Fit on train (and on the wide set), score every method on every other source.

    wide : (features, tags) of the wide training set, or None to leave its methods out."""
    train = [e for e in entries if e.case.source == "train"]
    models = fit_methods(train, bundles["paper_bundle"], cnn)
    order = [m for m in ORDER if wide is not None or m not in WIDE_METHODS]
    if wide is not None:
        raw = bundles["default_bundle"].manifest["provenance"]["classifier"]["recipe"]
        wide_x, wide_tags = wide
        for method, (descriptors, encoder) in WIDE_METHODS.items():
            recipe = Candidate(descriptors, str(raw["model"]), float(raw["C"]))
            models[method] = fit_wide(wide_x, wide_tags, recipe, encoder, raw["calibration"])
    results: dict[str, dict[str, Any]] = {}
    reliability: dict[str, Calibration] = {}
    for source in TEST_SOURCES:
        part = [e for e in entries if e.case.source == source]
        if not part:
            continue
        labels = np.array([e.case.label for e in part])
        truth = np.array([GARMENT_CLASSES.index(c) for c in labels])
        scored: dict[str, ProtocolResult] = {}
        features: dict[str, np.ndarray] = {}
        results[source] = {}
        for method in order:
            pred, proba = predict(method, models.get(method), part, bundles,
                                  cnn.test_views_stride, features)  # fmt: skip
            scored[method] = score_folds(GARMENT_CLASSES, [labels], [pred])
            results[source][method] = _summary(scored[method], labels)
            if proba is not None:
                ece, edges, conf, acc, count = expected_calibration_error(proba, truth)
                results[source][method]["ece"] = round(ece, 4)
                floor = ece_noise_floor(proba.max(1))
                results[source][method]["ece_floor"] = [round(f, 4) for f in floor]
                results[source][method]["mean_top_probability"] = round(
                    float(proba.max(1).mean()), 4
                )
                if method == "default_bundle":
                    results[source][method]["coverage"] = coverage(proba, truth)
                    right = float((proba.argmax(1) == truth).mean())
                    reliability[source] = Calibration(GARMENT_CLASSES, proba, truth, edges, conf,
                                                      acc, count, ece, right)  # fmt: skip
        counts = {c: int((labels == c).sum()) for c in GARMENT_CLASSES}
        results[source]["_meta"] = {
            "items": len({e.case.item for e in part}),
            "cameras": sorted({e.camera for e in part}),
            "per_class_configurations": counts,
        }
        if source != "in_distribution":
            title = f"{source}: designs, solvers or rigs the fits never saw"
            plot_confusions(source, scored, figures / f"generalization_{source}.png", title=title)
    title = "Default bundle on every benchmark source (synthetic; foreign meshes test only)"
    plot_reliability(reliability, figures / "generalization_reliability.png", title)
    plot_coverage({k: v["default_bundle"]["coverage"] for k, v in results.items()},
                  figures / "generalization_coverage.png")  # fmt: skip
    in_dist = results.pop("in_distribution")
    for by_method in results.values():
        for method in order:
            gap = in_dist[method]["overall"] - by_method[method]["overall"]
            by_method[method]["gap"] = round(gap, 4)
    trained = {"configurations": len(train), "items": len({e.case.item for e in train})}
    if wide is not None:
        trained["wide_configurations"] = int(len(wide[0]))
    return {"in_distribution": in_dist, "sources": results, "train": trained, "methods": order}


def plot_coverage(curves: dict[str, dict[str, dict[str, float | None]]], path: Path) -> Path:
    """Accuracy against coverage as the abstention threshold rises, one line per source."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for source, curve in curves.items():
        pts = [(float(v["coverage"] or 0.0), float(v["accuracy"]), t)
               for t, v in curve.items() if v["accuracy"] is not None]  # fmt: skip
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=source)
        for c, a, t in pts[1:]:
            ax.annotate(t, (c, a), fontsize=6, xytext=(2, 2), textcoords="offset points")
    ax.set(xlabel="coverage (share answered)", ylabel="accuracy on the answered",
           xlim=(0, 1.02), ylim=(0, 1.02),
           title="Default bundle: confidence_threshold against coverage")  # fmt: skip
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def markdown(report: dict[str, Any]) -> str:
    order = report["methods"]
    train = report["train"]
    lines = [
        "# Cross-design benchmark: garments the models never saw",
        "",
        "**All data synthetic** (no garment data can be downloaded here). `foreign_meshes*` rest "
        "on eight third-party garment meshes (MakeHuman CC0, DiffCloth MIT, EquiBot MIT) read "
        "from `../shared/foreign-garments` at run time, hung by our solver: test only, never "
        "fitted on or chosen on. `second_rig*` are seen by other cameras and mounts "
        "(`model_export/sensor/profiles.py`).",
        "",
        f"Run: `{report['command']}` ({report['seconds']:.0f} s on {report['cores']} cores).",
        "",
        "Which fits saw what:",
        "",
        f"- `train` source: {train['configurations']} captures of {train['items']} items of the "
        "product's original generator (sewn flat patterns, XPBD, our Kinect-v1-like rig); the "
        "rows fitted on it are the issue-10 baselines;",
        f"- the wide training set ({train.get('wide_configurations', 0)} captures, "
        "`model_export.datasets.wide_set`): the default bundle and the `wide_*` rows. It holds "
        "the rest-shape family, the mass-spring solver and the second rig too, so for those "
        "rows `second_rig`, `second_solver` and `rest_shapes` are new *items* of families "
        "they saw; only the `foreign_meshes*` sources are designs no fit has seen;",
        "- the paper bundle: the replicas of the paper's datasets and the garment sets.",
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
    every = {"in_distribution": report["in_distribution"], **report["sources"]}
    lines += ["", "## Calibration (ECE of the top probability, 10 bins)", "",
              "| method | " + " | ".join(every) + " |", "|---|" + "---|" * len(every)]  # fmt: skip
    for m in order:
        if all("ece" in v[m] for v in every.values()):
            eces = " | ".join(f"{v[m]['ece']:.3f}" for v in every.values())
            lines.append(f"| {METHODS[m]} | {eces} |")
    if all("ece_floor" in v["default_bundle"] for v in every.values()):
        floors = " | ".join(f"{v['default_bundle']['ece_floor'][0]:.3f} "
                            f"({v['default_bundle']['ece_floor'][1]:.3f})"
                            for v in every.values())  # fmt: skip
        lines += ["", "What chance alone gives on so few captures: the ECE that a perfectly "
                  "calibrated model with the default bundle's confidences would show, mean "
                  "(90th percentile) over 2,000 simulated outcomes "
                  "(`model_export.bundles.scoring.ece_noise_floor`). An ECE below the mean "
                  "cannot be told from perfect calibration here.", "",
                  "| | " + " | ".join(every) + " |", "|---|" + "---|" * len(every),
                  f"| noise floor, default bundle | {floors} |"]  # fmt: skip
    lines += ["", "![reliability](figures/generalization_reliability.png)", "",
              "## Abstaining: `confidence_threshold` against coverage (default bundle)", "",
              "| threshold | " + " | ".join(every) + " |",
              "|---|" + "---|" * len(every)]  # fmt: skip
    for t in (f"{x:.1f}" for x in COVERAGE_THRESHOLDS):
        cells = []
        for v in every.values():
            c = v["default_bundle"]["coverage"][t]
            acc = "-" if c["accuracy"] is None else f"{c['accuracy']:.2f}"
            cells.append(f"{acc} at {c['coverage']:.0%}")
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    lines += ["", "Accuracy on the answered captures at the share answered.", "",
              "![coverage](figures/generalization_coverage.png)", "",
              "## Per class (accuracy; captures per class in brackets)", ""]  # fmt: skip
    for source, v in every.items():
        meta = v.get("_meta", {})
        counts = meta.get("per_class_configurations", {})
        head = " | ".join(f"{c} [{counts.get(c, '?')}]" for c in GARMENT_CLASSES)
        lines += [f"### {source}", "", f"| method | {head} |", "|---|" + "---|" * 5]
        for m in order:
            per = v[m]["per_class"]
            lines.append(f"| {METHODS[m]} | " + " | ".join(
                f"{per[c]:.2f}" if c in per else "-" for c in GARMENT_CLASSES) + " |")  # fmt: skip
        if source != "in_distribution":
            lines += ["", f"![{source}](figures/generalization_{source}.png)"]
        lines.append("")
    return "\n".join(lines) + "\n"


def bundle_figures(report: dict[str, Any], method: str) -> dict[str, Any]:
    """A bundle's own figures from a benchmark report, as its bundle.json carries them."""
    out: dict[str, Any] = {"report": "reports/generalization.md", "command": report["command"]}
    d = report["in_distribution"][method]
    out["in_distribution"] = {"overall": d["overall"], "ece": d["ece"]}
    for source, v in report["sources"].items():
        out[source] = {"overall": v[method]["overall"], "per_class": v[method]["per_class"],
                       "ece": v[method]["ece"]}  # fmt: skip
    return out


def attach_figures(report: dict[str, Any], folders: dict[str, Path]) -> None:
    """Write each bundle's figures into its bundle.json (`provenance.cross_design_benchmark`).
    bundle.json is not among the files whose hashes the manifest checks."""
    for method, folder in folders.items():
        path = folder / "bundle.json"
        manifest = json.loads(path.read_text())
        manifest["provenance"]["cross_design_benchmark"] = bundle_figures(report, method)
        path.write_text(json.dumps(manifest, indent=2) + "\n")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    for var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--reduced", action="store_true", help="the CI mode: a few garments a source")
    ap.add_argument("--bundle", type=Path, default=Path("bundles/default"))
    ap.add_argument("--paper-bundle", type=Path, default=Path("bundles/paper"))
    ap.add_argument("--wide", type=Path, default=WIDE_ROOT,
                    help="the wide training set (its first 2 shards with --reduced)")  # fmt: skip
    ap.add_argument("--cache", type=Path, default=Path("data/cache/generalization"))
    ap.add_argument("--wide-cache", type=Path, default=FEATURE_CACHE,
                    help="wide-set features, shared with model_export.bundles.wide")  # fmt: skip
    ap.add_argument("--reports", type=Path, default=Path("reports"))
    ap.add_argument("--foreign", type=Path, help="folder of the foreign meshes (default shared/)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--attach-only", action="store_true",
                    help="only write the figures of reports/generalization.json into both "
                    "bundles' bundle.json (after a bundle is rewritten)")  # fmt: skip
    argv = sys.argv[1:] if argv is None else argv
    a = ap.parse_args(argv)
    folders = {"default_bundle": a.bundle, "paper_bundle": a.paper_bundle}
    if a.attach_only:
        stored: dict[str, Any] = json.loads((a.reports / "generalization.json").read_text())
        attach_figures(stored, folders)
        return stored
    started = time.perf_counter()
    bundles = {"default_bundle": load_bundle(a.bundle, threads=1),
               "paper_bundle": load_bundle(a.paper_bundle, threads=1)}  # fmt: skip
    for b in bundles.values():
        if b.classes != GARMENT_CLASSES:
            raise SystemExit(f"the bundle's classes {b.classes} are not {GARMENT_CLASSES}")
    default, paper = bundles["default_bundle"], bundles["paper_bundle"]
    shared = replace(default.preprocessing, descriptors=(), test_time_samples=1,
                     test_time_turns=False)  # fmt: skip
    # The captures are fused once, so the bundles must fuse alike; the default bundle may
    # draw and encode otherwise (`_own_features`).
    if shared != paper.preprocessing:
        raise SystemExit("the two bundles must share the fusion settings")
    sizes = REDUCED if a.reduced else FULL
    entries = build(cases(sizes, a.foreign), paper.preprocessing, a.cache, a.workers, a.foreign)
    wide = None
    if any(a.wide.glob("shard-*.npz")):
        shards = REDUCED_WIDE_SHARDS if a.reduced else None
        features, tags, _ = wide_features(a.wide, a.paper_bundle / "encoder.onnx",
                                          a.wide_cache, a.workers, shards)  # fmt: skip
        wide = (features, tags)
    cnn = DepthCnnSettings(epochs=1 if a.reduced else 4)
    report = evaluate(entries, bundles, wide, cnn, a.reports / "figures")
    report["command"] = " ".join(["python -m model_export.evaluation.generalization", *argv])
    report["seconds"] = time.perf_counter() - started
    report["cores"] = os.cpu_count()
    report["sizes"] = asdict(sizes)
    a.reports.mkdir(parents=True, exist_ok=True)
    (a.reports / "generalization.json").write_text(json.dumps(report, indent=1) + "\n")
    (a.reports / "generalization.md").write_text(markdown(report))
    if not a.reduced:
        attach_figures(report, folders)
    for name, v in {"in_distribution": report["in_distribution"], **report["sources"]}.items():
        print(f"  {name}: " + ", ".join(f"{m} {v[m]['overall']:.2f}" for m in report["methods"]))
    return report


if __name__ == "__main__":
    main()
