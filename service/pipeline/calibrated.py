"""The paper bundle's classifier answered in numpy: scikit-learn's arithmetic without its checks.

The paper's configuration is a linear SVM over standardised features, calibrated per class by
Platt's sigmoid over the folds of `CalibratedClassifierCV` (`model_export.bundles.svm`). Its
`predict_proba` on one capture's feature took 6.9 ms, nearly all of it scikit-learn validating
the same row again in each of the five folds' scaler, SVM and five calibrators
(`benchmarks/classifier_stage.py`). `CalibratedSvm` computes what those calls compute, in the
same order and the same dtypes (scikit-learn 1.9: the scaler's mean and scale cast to the row's
float dtype, then X @ coef_.T + intercept_, expit(-(a T + b)), each fold's rows normalised, the
folds' mean), so the probabilities are the same bits (tested against scikit-learn's own on
random rows of the paper bundle's width). `calibrated_svm` returns None for any other estimator,
or where scikit-learn no longer has the classes it checks for, and the service then asks the
estimator itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.special import expit


class CalibratedSvm:
    """A fitted `CalibratedClassifierCV(Pipeline(StandardScaler, LinearSVC), method="sigmoid")`
    of three or more classes, as arrays."""

    def __init__(self, folds: list[tuple[Any, ...]], n_classes: int, width: int) -> None:
        self.folds = folds
        self.n_classes = n_classes
        self.width = width

    def predict_proba(self, x: np.ndarray) -> np.ndarray | None:
        """(S, C) float64 as the estimator's `predict_proba`; None for an input scikit-learn
        would treat otherwise (not a finite 2-D float32 or float64 array of the fitted width)."""
        if not (isinstance(x, np.ndarray) and x.dtype in (np.float32, np.float64)
                and x.ndim == 2 and x.shape[1] == self.width and np.isfinite(x).all()):  # fmt: skip
            return None
        mean_proba = np.zeros((x.shape[0], self.n_classes))
        for mean, scale, coef_T, intercept, columns, a, b in self.folds:
            z = np.array(x, copy=True)  # StandardScaler.transform: copy, then in place
            z -= mean.astype(z.dtype)
            z /= scale.astype(z.dtype)
            scores = z @ coef_T + intercept
            proba = np.zeros((x.shape[0], self.n_classes))
            for k, column in enumerate(columns):
                proba[:, column] = expit(-(a[k] * scores[:, k] + b[k]))
            denominator = np.sum(proba, axis=1)[:, np.newaxis]
            uniform = np.full_like(proba, 1 / self.n_classes)
            proba = np.divide(proba, denominator, out=uniform, where=denominator != 0)
            proba[(proba > 1.0) & (proba <= 1.0 + 1e-5)] = 1.0
            mean_proba += proba
        mean_proba /= len(self.folds)
        return mean_proba


def calibrated_svm(estimator: Any) -> CalibratedSvm | None:
    """The estimator as a `CalibratedSvm`, or None where it is not exactly that kind."""
    try:  # `_SigmoidCalibration` is scikit-learn's own, not its API: gone, nothing is taken over
        from sklearn.calibration import CalibratedClassifierCV, _SigmoidCalibration
        from sklearn.pipeline import Pipeline
        from sklearn.preprocessing import LabelEncoder, StandardScaler
        from sklearn.svm import LinearSVC
    except ImportError:
        return None

    if not isinstance(estimator, CalibratedClassifierCV) or estimator.method != "sigmoid":
        return None
    n_classes = len(estimator.classes_)
    folds = []
    width = None
    for fold in getattr(estimator, "calibrated_classifiers_", []):
        pipe = fold.estimator
        if not (isinstance(pipe, Pipeline) and len(pipe.steps) == 2 and n_classes > 2):
            return None
        scaler, svc = pipe.steps[0][1], pipe.steps[1][1]
        if not (type(scaler) is StandardScaler and scaler.with_mean and scaler.with_std
                and type(svc) is LinearSVC and svc.coef_.shape[0] == n_classes
                and all(type(c) is _SigmoidCalibration for c in fold.calibrators)):  # fmt: skip
            return None
        columns = LabelEncoder().fit(fold.classes).transform(svc.classes_)
        a = np.array([c.a_ for c in fold.calibrators], dtype=np.float64)
        b = np.array([c.b_ for c in fold.calibrators], dtype=np.float64)
        folds.append((scaler.mean_, scaler.scale_, svc.coef_.T, svc.intercept_, columns, a, b))
        width = scaler.mean_.shape[0]
    if not folds or width is None:
        return None
    return CalibratedSvm(folds, n_classes, width)
