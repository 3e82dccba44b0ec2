"""A seed ensemble: the same classifier fitted several times, each from its own random start.

An MLP fitted on the same features from another seed (its initial weights, its early-stopping
hold-out, the order of its mini-batches) answers differently on a few percent of garments of an
unseen design; the mean of several such fits varies less than any one of them. `SeedEnsemble`
fits `seeds` clones of one estimator, the i-th with ``random_state=i``, and answers with the
softmax of their mean logits (`novelty.logits_of`), so `novelty.NoveltyTemperature` scales it
like any one model. Loaded by the service like any estimator with ``predict_proba``.

Two variants, scored by `model_export.evaluation.ensemble_variants`: each member fitted on its
own bootstrap of the rows (`bootstrap`, bagging), and `MeanLogits`, the mean logits of models
of different kinds (e.g. the seed ensemble and gradient-boosted trees).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, clone

from service.pipeline.novelty import logits_of, softmax


class _MeanOfLogits(ClassifierMixin, BaseEstimator):
    """What both ensembles share: fitted `estimators_`, answered by the softmax of their mean
    logits."""

    estimators_: list[Any]

    def _agreed(self) -> Any:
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


class SeedEnsemble(_MeanOfLogits):
    """`seeds` clones of `estimator`, fitted with random_state 0 .. seeds - 1; mean logits.

    bootstrap : the i-th member is fitted on n rows drawn with replacement from the n rows,
        drawn by numpy's default generator seeded i (its sample weights drawn with them).
    sample_weight (fit) : passed to every member's fit.
    """

    def __init__(self, estimator: Any = None, seeds: int = 5, bootstrap: bool = False) -> None:
        self.estimator = estimator
        self.seeds = seeds
        self.bootstrap = bootstrap

    def fit(self, x: np.ndarray, y: np.ndarray, sample_weight: np.ndarray | None = None
            ) -> SeedEnsemble:  # fmt: skip
        if self.estimator is None or self.seeds < 1:
            raise ValueError("a seed ensemble needs an estimator and at least one seed")
        x, y = np.asarray(x), np.asarray(y)
        self.estimators_ = []
        for s in range(self.seeds):
            rows = (np.random.default_rng(s).integers(0, len(y), len(y))
                    if self.bootstrap else slice(None))  # fmt: skip
            weights = {} if sample_weight is None else {"sample_weight": sample_weight[rows]}
            member = clone(self.estimator).set_params(random_state=s)
            self.estimators_.append(member.fit(x[rows], y[rows], **weights))
        return self._agreed()


class MeanLogits(_MeanOfLogits):
    """Clones of `estimators` (models of different kinds on the same input), each fitted on all
    the rows; the softmax of the mean of their logits (`novelty.logits_of`: a decision function,
    or a ReLU MLP's output layer), each model weighing the same."""

    def __init__(self, estimators: tuple[Any, ...] = ()) -> None:
        self.estimators = estimators

    def fit(self, x: np.ndarray, y: np.ndarray) -> MeanLogits:
        if len(self.estimators) < 1:
            raise ValueError("a mean of logits needs at least one estimator")
        self.estimators_ = [clone(e).fit(x, y) for e in self.estimators]
        return self._agreed()
