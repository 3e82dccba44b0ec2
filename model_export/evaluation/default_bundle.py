"""The evaluated default bundle: its SVM fitted on every replica capture, its summary attached.

The encoder is the one the evaluation measured (copied unchanged from the evaluated bundle); the
classifier is `model_export.bundles.svm.fit_svm` (C by item-grouped CV, sigmoid-calibrated) on the
service features of every fused replica configuration plus, optionally, extra fused garment
sets (`model_export.datasets.garment_set`: garments of other seeds, 36 views a turn, and towels
held at a corner, which the paper's datasets lack).

Two checks say how the bundle does on garments it never saw: the replica-only SVM classifying
every extra set, and a cross-check where each extra set in turn is classified by an SVM fitted
on the replicas and the other extra sets (the shipped SVM is fitted on all of them).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.features import encoder_features
from model_export.bundles.svm import fit_svm
from model_export.bundles.write import write_bundle
from model_export.datasets.garment_set import load_set
from model_export.evaluation.protocol import score_folds
from service.bundle import Bundle


def _accuracy(predicted: np.ndarray, labels: np.ndarray, classes: tuple[str, ...]) -> dict:
    r = score_folds(classes, [labels], [predicted])
    per_class = {c: round(v, 4) for c, v in r.per_class.items() if (labels == c).any()}
    return {"configurations": int(len(labels)), "overall": round(r.overall, 4),
            "per_class": per_class}  # fmt: skip


Part = tuple[np.ndarray, np.ndarray, np.ndarray]  # (features, labels, item ids)


def _pooled(parts: list[Part]) -> Part:
    """The parts' features, labels and item ids, each concatenated in order."""
    x, y, g = (np.concatenate(column) for column in zip(*parts, strict=True))
    return x, y, g


def extra_set(bundle: Bundle, path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """(features, labels, item ids, configs) of one fused garment set, as the service sees it."""
    configs, clouds = load_set(path)
    features = encoder_features(clouds, bundle.encoder, bundle.preprocessing)
    labels = np.array([c.class_name for c in configs])
    items = np.array([f"{path.stem}:{c.item_id}" for c in configs])
    return features, labels, items, configs


def write_default_bundle(
    evaluated: Bundle,
    evaluated_dir: Path,
    out_dir: Path,
    features: np.ndarray,
    labels: np.ndarray,
    items: np.ndarray,
    datasets: np.ndarray,
    summary: dict[str, Any],
    extra_sets: tuple[Path, ...] = (),
) -> dict[str, Any]:
    """Fit the SVM on the replica captures and the extra sets, write the bundle, and return
    the classifier's record (data, C, checks).

    Parameters
    ----------
    features : (S, 512) the evaluated encoder's service features of every replica capture.
    labels, items, datasets : (S,) class names, item ids and replica dataset names.
    summary : the evaluation's headline figures, stored under provenance.evaluation.
    """
    classes = evaluated.classes
    sets = [extra_set(evaluated, p) for p in extra_sets]
    replicas: Part = (features, labels, items)
    parts: list[Part] = [s[:3] for s in sets]
    checks: dict[str, Any] = {}
    if sets:
        replica_only = fit_svm(*replicas).estimator
        x_extra, y_extra, _ = _pooled(parts)
        checks["replica_svm_on_extra_sets"] = _accuracy(
            replica_only.predict(x_extra), y_extra, classes
        )
        held_out = {}
        for i, (path, (x, y, _)) in enumerate(zip(extra_sets, parts, strict=True)):
            fit = fit_svm(*_pooled([replicas, *parts[:i], *parts[i + 1 :]]))
            held_out[str(path)] = _accuracy(fit.estimator.predict(x), y, classes)
        checks["cross_check_each_extra_set_held_out"] = held_out
        checks["cross_check_mean_overall"] = round(
            float(np.mean([v["overall"] for v in held_out.values()])), 4
        )
    all_features, all_labels, all_items = _pooled([replicas, *parts])
    fit = fit_svm(all_features, all_labels, all_items)
    grasp_modes = Counter(c.grasp_mode for s in sets for c in s[3])
    classifier: dict[str, Any] = {
        "data": "synthetic: every replica capture of the paper's datasets (model_export."
        "datasets.replicas) plus the extra garment sets (model_export.datasets.garment_set); "
        "XPBD cloth, virtual "
        "Kinect-class depth sensor, fused by the service pipeline",
        "configurations": int(len(all_labels)),
        "items": len(set(all_items.tolist())),
        "per_class": dict(Counter(all_labels.tolist())),
        "replica_datasets": dict(Counter(datasets.tolist())),
        "extra_sets": {
            str(p): {"configurations": int(len(s[1])), "items": len(set(s[2].tolist()))}
            for p, s in zip(extra_sets, sets, strict=True)
        },
        "extra_sets_grasp_modes": dict(grasp_modes),
        "C": fit.C,
        "cv_accuracy_by_C": {str(k): round(v, 4) for k, v in fit.cv_accuracy.items()},
        "cv": "item-grouped: leave-one-item-out up to 10 items, else 10 grouped folds",
        "checks": checks,
    }
    provenance = {
        "encoder": evaluated.manifest.get("provenance", {}).get("encoder", {}),
        "classifier": classifier,
        "evaluation": summary,
    }
    write_bundle(out_dir, evaluated_dir / "encoder.onnx", fit.estimator,
                 evaluated.preprocessing, provenance, evaluated.bundle_id,
                 classes)  # fmt: skip
    return classifier
