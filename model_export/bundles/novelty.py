"""Fitting `service.pipeline.novelty.NoveltyTemperature` on held-out predictions.

The temperature's two numbers are fitted on the predictions of models that did not see what
they predict, pooled over two kinds of split of the training set, so that they cover both
situations the service meets:

- each design family or rig held out in turn (a garment unlike any fitted on);
- items held out within the families (a new garment of a known kind).

Each split's distances are measured from that split's own training features, as the shipped
model's are from all of them. The negative log-likelihood of the held-out truth is minimised
over (a, b) with b >= 0.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from joblib import Parallel, delayed
from scipy.optimize import minimize
from sklearn.base import BaseEstimator
from sklearn.covariance import LedoitWolf

from model_export.bundles.scoring import softmax_nll
from service.pipeline.novelty import NoveltyTemperature, logits_of, temperature_of

Split = tuple[np.ndarray, np.ndarray]
ITEM_FOLDS = 5
B_MAX = 4.0


def distance_statistics(
    model: BaseEstimator, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """(location, whitening, d0) of a fitted scaler + model's training features `x`:
    the shrunk covariance's mean and the Cholesky factor of its precision, and the median
    distance per dimension of the training features themselves."""
    z = model[:-1].transform(np.asarray(x, dtype=np.float64))
    shrunk = LedoitWolf().fit(z)
    whitening = np.linalg.cholesky(shrunk.precision_)
    u = (z - shrunk.location_) @ whitening
    d0 = float(np.median(np.sqrt((u * u).sum(axis=1) / u.shape[1])))
    return shrunk.location_, whitening, d0


def item_splits(items: np.ndarray, folds: int = ITEM_FOLDS, seed: int = 0) -> list[Split]:
    """(train, test) pairs holding out a fifth of the items each, every configuration of an
    item on one side."""
    names = np.unique(items)
    fold = np.random.default_rng(seed).permutation(len(names)) % folds
    of = fold[np.searchsorted(names, items)]
    return [(np.flatnonzero(of != k), np.flatnonzero(of == k)) for k in range(folds)]


def fit_temperature_curve(logits: np.ndarray, distance: np.ndarray, truth: np.ndarray
                          ) -> tuple[float, float]:  # fmt: skip
    """(a, b) minimising the NLL of softmax(logits / (exp(a) * distance ** b)), b in [0, 4]."""

    def nll(p: np.ndarray) -> float:
        return softmax_nll(logits, truth, temperature_of(distance, p[0], p[1]))

    best = minimize(nll, np.array([0.0, 0.5]), method="L-BFGS-B",
                    bounds=[(-3.0, 3.0), (0.0, B_MAX)])  # fmt: skip
    return float(best.x[0]), float(best.x[1])


def _held_out_part(
    make: Callable[[], BaseEstimator], x: np.ndarray, labels: np.ndarray, split: Split
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    train, test = split
    part = make().fit(x[train], labels[train])
    location, whitening, d0 = distance_statistics(part, x[train])
    probe = NoveltyTemperature(part, location, whitening, d0, 0.0, 0.0)
    logits = logits_of(part[-1], part[:-1].transform(x[test]))
    return logits, probe.distance(x[test]), np.searchsorted(part.classes_, labels[test])


def held_out_logits(
    make: Callable[[], BaseEstimator], x: np.ndarray, labels: np.ndarray, splits: list[Split],
    workers: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Pooled (logits, distance relative to the split's training median, truth index) of every
    split's test part, predicted by a model fitted on its training part; `workers` splits fitted
    side by side (each fit is its own, so the numbers do not depend on it)."""
    parts = Parallel(n_jobs=workers)(delayed(_held_out_part)(make, x, labels, s) for s in splits)
    logits, distance, truth = zip(*parts, strict=True)
    return np.concatenate(logits), np.concatenate(distance), np.concatenate(truth)


def fit_novelty(
    make: Callable[[], BaseEstimator],
    x: np.ndarray,
    labels: np.ndarray,
    splits: list[Split],
    workers: int = 1,
) -> NoveltyTemperature:
    """The model fitted on all of `x`, its temperature curve fitted on `splits`' held-out
    predictions (family and item splits, as the caller gives them; `workers` at a time)."""
    logits, distance, truth = held_out_logits(make, x, labels, splits, workers)
    a, b = fit_temperature_curve(logits, distance, truth)
    model = make().fit(x, labels)
    location, whitening, d0 = distance_statistics(model, x)
    return NoveltyTemperature(model, location, whitening, d0, a, b)
