"""Probabilities that grow less sure away from the training data.

A linear model's softmax says nothing about whether its input looks like anything it was fitted
on: a garment of a design it never saw gets as sharp an answer as one it knows. `NoveltyTemperature`
divides the model's logits by a temperature that rises with the input's distance from the
training features:

    T(x) = exp(a) * (d(x) / d0) ** b,    b >= 0,

where d(x) is the Mahalanobis distance of the standardised feature from the training features'
mean (covariance shrunk by Ledoit-Wolf), per dimension, and d0 its median over the training
features. The argmax is the model's own: only the confidence moves, so accuracy and the
answers are unchanged. `a` and `b` are fitted by `model_export.bundles.novelty` on held-out
predictions (families and items the model did not see), never on the test sources.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.preprocessing import StandardScaler


class NoveltyTemperature:
    """A fitted scaler + linear model or MLP (an sklearn Pipeline) whose temperature rises with the
    input's distance from its training features. Loaded by the service like any estimator with
    ``predict_proba`` and ``classes_``."""

    def __init__(self, model: Any, location: np.ndarray, whitening: np.ndarray, d0: float,
                 a: float, b: float) -> None:  # fmt: skip
        if b < 0 or d0 <= 0:
            raise ValueError("the temperature must not fall with the distance (b >= 0, d0 > 0)")
        self.model = model
        self.location = np.asarray(location, dtype=np.float64)
        self.whitening = np.asarray(whitening, dtype=np.float64)
        self.d0 = float(d0)
        self.a = float(a)
        self.b = float(b)

    @property
    def classes_(self) -> np.ndarray:
        return self.model.classes_

    def distance(self, x: np.ndarray) -> np.ndarray:
        """(S,) Mahalanobis distance per dimension of standardised features from the training
        mean, relative to the training median (1 is a typical training feature)."""
        return self._distance(self._standardised(x))

    def _standardised(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        steps = self.model[:-1]
        scaler = steps[0] if len(steps) == 1 else None
        if (isinstance(scaler, StandardScaler) and scaler.with_mean and scaler.with_std
                and x.ndim == 2 and x.shape[1] == len(scaler.mean_)
                and np.isfinite(x).all()):  # fmt: skip
            # StandardScaler.transform's own arithmetic (x -= mean_, then x /= scale_) without
            # its input checks, which took 180 of the 660 us of a capture's answer; any input
            # they would refuse goes to them.
            return (x - scaler.mean_) / scaler.scale_
        return steps.transform(x)

    def _distance(self, z: np.ndarray) -> np.ndarray:
        u = (z - self.location) @ self.whitening
        return np.sqrt((u * u).sum(axis=1) / u.shape[1]) / self.d0

    def temperature(self, x: np.ndarray) -> np.ndarray:
        return temperature_of(self.distance(x), self.a, self.b)

    def decision_function(self, x: np.ndarray) -> np.ndarray:
        z = self._standardised(x)  # once, for the logits and the distance
        t = temperature_of(self._distance(z), self.a, self.b)
        return logits_of(self.model[-1], z) / t[:, None]

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        return softmax(self.decision_function(x))

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self.model.predict(x)


def logits_of(final: Any, z: np.ndarray) -> np.ndarray:
    """(S, C) scores before the softmax of a pipeline's last step on its standardised input:
    a linear model's decision function, or a ReLU MLP's output layer (`MLPClassifier`, which
    has no decision function; its `predict_proba` is the softmax of these)."""
    if hasattr(final, "decision_function"):
        return np.asarray(final.decision_function(z))
    relu = getattr(final, "activation", None) == "relu"
    if not relu or getattr(final, "out_activation_", None) != "softmax":
        raise ValueError("logits need a linear model or a multi-class ReLU MLP")
    h = np.asarray(z, dtype=np.float64)
    for w, b in zip(final.coefs_[:-1], final.intercepts_[:-1], strict=True):
        h = np.maximum(h @ w + b, 0.0)
    return h @ final.coefs_[-1] + final.intercepts_[-1]


def temperature_of(distance: np.ndarray, a: float, b: float) -> np.ndarray:
    """exp(a) * distance ** b, the distance floored at a hundredth of the training median."""
    return np.exp(a + b * np.log(np.maximum(distance, 1e-2)))


def softmax(logits: np.ndarray) -> np.ndarray:
    z = logits - logits.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)
