"""The classifier as served: its MLPs' weights frozen and converted once, the same bits."""

from __future__ import annotations

import joblib
import numpy as np
import pytest
from sklearn.neural_network import MLPClassifier

from service.pipeline.classifier import GarmentClassifier
from service.pipeline.novelty import freeze_layers, is_frozen, logits_of
from tests.conftest import DEFAULT_BUNDLE


def test_the_served_classifier_gives_the_unfrozen_estimators_bits():
    raw = joblib.load(DEFAULT_BUNDLE / "classifier.joblib")
    served = GarmentClassifier(joblib.load(DEFAULT_BUNDLE / "classifier.joblib"),
                               tuple(str(c) for c in raw.classes_))  # fmt: skip
    members = served.estimator.model[-1].estimators_
    assert len(members) == 5 and all(is_frozen(m) for m in members)
    assert members[0].coefs_[0].dtype == np.float32  # the case the conversion is kept for
    assert not is_frozen(raw.model[-1].estimators_[0])
    rng = np.random.default_rng(0)
    width = raw.model[0].mean_.shape[0]
    for rows in (1, 7):
        x = rng.normal(0.0, 1.0, (rows, width)).astype(np.float32)
        np.testing.assert_array_equal(served.estimator.predict_proba(x), raw.predict_proba(x))


def _mlp(seed: int) -> MLPClassifier:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(60, 4)).astype(np.float32)
    return MLPClassifier((8,), max_iter=50, random_state=seed).fit(x, np.arange(60) % 3)


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
def test_frozen_weights_are_used_only_while_they_are_the_mlps():
    mlp = _mlp(0)
    z = np.random.default_rng(1).normal(size=(5, 4))
    before = logits_of(mlp, z)
    freeze_layers(mlp)
    np.testing.assert_array_equal(logits_of(mlp, z), before)
    with pytest.raises(ValueError, match="read-only"):
        mlp.coefs_[0][0, 0] = 1.0  # a frozen model cannot be changed in place ...
    other = _mlp(1)
    mlp.coefs_, mlp.intercepts_ = other.coefs_, other.intercepts_  # ... only given new weights
    np.testing.assert_array_equal(logits_of(mlp, z), logits_of(other, z))


def test_the_paper_bundles_svm_in_numpy_gives_scikit_learns_bits():
    """`calibrated.CalibratedSvm` against `CalibratedClassifierCV.predict_proba` of the paper
    bundle: float32 rows (as served) and float64 rows, one and several, bit for bit; inputs it
    does not take go to scikit-learn."""
    from service.pipeline.calibrated import calibrated_svm

    estimator = joblib.load(DEFAULT_BUNDLE.parent / "paper" / "classifier.joblib")
    fast = calibrated_svm(estimator)
    assert fast is not None and len(fast.folds) == 5
    rng = np.random.default_rng(4)
    for rows, dtype in ((1, np.float32), (9, np.float32), (3, np.float64)):
        x = rng.normal(0.0, 2.0, (rows, fast.width)).astype(dtype)
        np.testing.assert_array_equal(fast.predict_proba(x), estimator.predict_proba(x))
    assert fast.predict_proba(np.full((1, fast.width), np.nan, np.float32)) is None
    assert fast.predict_proba(np.zeros((1, fast.width + 1), np.float32)) is None
    classes = ("pants", "shorts", "shirt", "tshirt", "towel")
    served, asked = GarmentClassifier(estimator, classes), GarmentClassifier(estimator, classes)
    asked._svm = None  # scikit-learn's own predict_proba
    x = rng.normal(size=(2, fast.width)).astype(np.float32)
    np.testing.assert_array_equal(served.probabilities(x), asked.probabilities(x))
    # The default bundle's estimator is another kind: answered by itself.
    assert calibrated_svm(joblib.load(DEFAULT_BUNDLE / "classifier.joblib")) is None
