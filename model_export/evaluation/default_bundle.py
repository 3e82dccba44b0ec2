"""The evaluated default bundle: its SVM fitted on every replica capture, its summary attached.

The encoder is the one the evaluation measured (copied unchanged from the evaluated bundle); the
classifier is `model_export.svm.fit_svm` (C by item-grouped CV, sigmoid-calibrated) on the
service features of every fused replica configuration. Optional independent sets (fused clouds
of garments made with other seeds, `model_export.garment_set`) are classified by the fitted
bundle as a check that it generalises beyond the items it was fitted on.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundle_build import write_bundle
from model_export.evaluation.baselines import encoder_features
from model_export.garment_set import load_set
from model_export.svm import fit_svm
from service.bundle import Bundle


def independent_check(bundle: Bundle, estimator: Any, sets: tuple[Path, ...]) -> dict[str, Any]:
    """Accuracy of the fitted classifier on fused garment sets it never saw (0-1)."""
    configs, clouds = [], []
    for path in sets:
        more_configs, more_clouds = load_set(path)
        configs += more_configs
        clouds += more_clouds
    labels = np.array([c.class_name for c in configs])
    predicted = estimator.predict(encoder_features(clouds, bundle.encoder, bundle.preprocessing))
    per_class = {c: round(float((predicted[labels == c] == c).mean()), 4)
                 for c in bundle.classes if (labels == c).any()}  # fmt: skip
    return {
        "sets": [str(p) for p in sets],
        "configurations": len(configs),
        "items": len({c.item_id for c in configs}),
        "overall": round(float((predicted == labels).mean()), 4),
        "per_class": per_class,
    }


def write_default_bundle(
    evaluated: Bundle,
    evaluated_dir: Path,
    out_dir: Path,
    features: np.ndarray,
    labels: np.ndarray,
    items: np.ndarray,
    datasets: np.ndarray,
    summary: dict[str, Any],
    check_sets: tuple[Path, ...] = (),
) -> dict[str, Any]:
    """Fit the SVM on all given captures and write the bundle; returns its classifier record.

    Parameters
    ----------
    features : (S, 512) the evaluated encoder's service features of every replica capture.
    labels, items, datasets : (S,) class names, item ids and replica dataset names.
    summary : the evaluation's headline figures, stored under provenance.evaluation.
    """
    fit = fit_svm(features, labels, items)
    classifier: dict[str, Any] = {
        "data": "synthetic replicas of the paper's datasets (model_export.replicas): XPBD cloth, "
        "virtual Kinect-class depth sensor, fused by the service pipeline",
        "configurations": int(len(labels)),
        "items": len(set(items.tolist())),
        "per_class": dict(Counter(labels.tolist())),
        "datasets": dict(Counter(datasets.tolist())),
        "C": fit.C,
        "cv_accuracy_by_C": {str(k): round(v, 4) for k, v in fit.cv_accuracy.items()},
        "cv": "item-grouped: leave-one-item-out up to 10 items, else 10 grouped folds",
    }
    if check_sets:
        classifier["independent_check"] = independent_check(evaluated, fit.estimator, check_sets)
    provenance = {
        "encoder": evaluated.manifest.get("provenance", {}).get("encoder", {}),
        "classifier": classifier,
        "evaluation": summary,
    }
    write_bundle(out_dir, evaluated_dir / "encoder.onnx", fit.estimator,
                 evaluated.preprocessing, provenance, evaluated.bundle_id,
                 evaluated.classes)  # fmt: skip
    return classifier
