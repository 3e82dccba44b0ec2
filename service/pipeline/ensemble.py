"""A seed ensemble: the same classifier fitted several times, each from its own random start.

An MLP fitted on the same features from another seed (its initial weights, its early-stopping
hold-out, the order of its mini-batches) answers differently on a few percent of garments of an
unseen design; the mean of several such fits varies less than any one of them. `SeedEnsemble`
fits `seeds` clones of one estimator, the i-th with ``random_state=i``, and answers with the
softmax of their mean logits (`novelty.logits_of`), so `novelty.NoveltyTemperature` scales it
like any one model. Loaded by the service like any estimator with ``predict_proba``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, clone

from service.pipeline.novelty import logits_of, softmax


class SeedEnsemble(ClassifierMixin, BaseEstimator):
    """`seeds` clones of `estimator`, fitted with random_state 0 .. seeds - 1; mean logits."""

    def __init__(self, estimator: Any = None, seeds: int = 5) -> None:
        self.estimator = estimator
        self.seeds = seeds

    def fit(self, x: np.ndarray, y: np.ndarray) -> SeedEnsemble:
        if self.estimator is None or self.seeds < 1:
            raise ValueError("a seed ensemble needs an estimator and at least one seed")
        self.estimators_ = [clone(self.estimator).set_params(random_state=s).fit(x, y)
                            for s in range(self.seeds)]  # fmt: skip
        self.classes_ = self.estimators_[0].classes_
        for e in self.estimators_[1:]:
            if not np.array_equal(e.classes_, self.classes_):
                raise ValueError("the ensemble's members disagree on the classes")
        return self

    def decision_function(self, x: np.ndarray) -> np.ndarray:
        """(S, C) the members' mean logits."""
        return np.mean([logits_of(e, x) for e in self.estimators_], axis=0)

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        return softmax(self.decision_function(x))

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self.classes_[np.argmax(self.decision_function(x), axis=1)]
