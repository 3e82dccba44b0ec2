"""The garment classifier: a calibrated linear SVM over encoder features, loaded with joblib."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import joblib
import numpy as np

from service.errors import BundleError
from service.pipeline.calibrated import calibrated_svm
from service.pipeline.novelty import freeze_layers


class GarmentClassifier:
    """Class probabilities from 512-D features, in the bundle's class order."""

    def __init__(self, estimator: Any, classes: tuple[str, ...]) -> None:
        if not hasattr(estimator, "predict_proba"):
            raise BundleError("the classifier has no predict_proba: it is not calibrated.")
        predicted = [str(c) for c in getattr(estimator, "classes_", ())]
        if sorted(predicted) != sorted(classes):
            raise BundleError(
                f"the classifier predicts {predicted} but the bundle names {list(classes)}."
            )
        freeze_layers(estimator)  # its MLPs' weights converted to float64 once, not per call
        self._svm = calibrated_svm(estimator)  # the paper's SVM without scikit-learn's checks
        self.estimator = estimator
        self.classes = classes
        self._columns = np.array([predicted.index(c) for c in classes])

    @classmethod
    def load(cls, path: Path, classes: tuple[str, ...]) -> GarmentClassifier:
        try:
            estimator = joblib.load(path)
        except Exception as exc:  # joblib surfaces pickle's many error types
            raise BundleError(f"{path.name} could not be unpickled: {exc}") from exc
        return cls(estimator, classes)

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        """(B, 512) float32 -> (B, C) float64 rows summing to 1, columns in `classes` order."""
        fast = None if self._svm is None else self._svm.predict_proba(features)
        raw = self.estimator.predict_proba(features) if fast is None else fast
        proba = np.asarray(raw, dtype=np.float64)
        proba = proba[:, self._columns]
        return proba / proba.sum(axis=1, keepdims=True)
