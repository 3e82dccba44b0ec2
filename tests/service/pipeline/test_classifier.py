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
