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

import weakref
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
    layers = _frozen_layers(final) or list(zip(final.coefs_, final.intercepts_, strict=True))
    for w, b in layers[:-1]:
        h = np.maximum(h @ w + b, 0.0)
    w, b = layers[-1]
    return h @ w + b


# An MLP's weight arrays and their float64 conversions, kept by `freeze_layers` beside the
# MLP rather than on it (a frozen model pickled again holds no copies).
_FROZEN: weakref.WeakKeyDictionary[
    Any, tuple[list[np.ndarray], list[tuple[np.ndarray, np.ndarray]]]
] = weakref.WeakKeyDictionary()


def freeze_layers(estimator: Any) -> None:
    """Make every MLP inside `estimator` (a NoveltyTemperature, a pipeline, an ensemble, or an
    MLP) read-only, and keep its weights converted to float64 once for `logits_of`.

    An MLP fitted on float32 features holds float32 weights; `logits_of` multiplies float64
    rows by them, and numpy converted each weight matrix to float64 on every call (a capture's
    five members: 0.4 of its 0.6 ms). The kept copies are those conversions, made once, so the
    products are the same bits (tested). The service freezes its classifier when it loads it
    (`GarmentClassifier`). A frozen MLP fitted again in place (warm_start, partial_fit) raises
    on its read-only weights rather than being multiplied by stale copies; one refitted with new
    weight arrays, or whose weights can be written, is multiplied as before."""
    if hasattr(estimator, "coefs_") and hasattr(estimator, "intercepts_"):
        arrays = [*estimator.coefs_, *estimator.intercepts_]
        for a in arrays:
            a.setflags(write=False)
        layers = zip(estimator.coefs_, estimator.intercepts_, strict=True)
        converted = [(np.asarray(w, np.float64), np.asarray(b, np.float64)) for w, b in layers]
        _FROZEN[estimator] = (arrays, converted)
        return
    inner = getattr(estimator, "model", None)
    parts = [] if inner is None else [inner]
    parts += [step for _, step in getattr(estimator, "steps", [])]
    parts += list(getattr(estimator, "estimators_", []))
    for part in parts:
        freeze_layers(part)


def is_frozen(estimator: Any) -> bool:
    """Whether `freeze_layers` keeps float64 weights for this MLP."""
    return estimator in _FROZEN


def _frozen_layers(final: Any) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The float64 weights `freeze_layers` kept, while they are still those of the MLP."""
    kept = _FROZEN.get(final)
    if kept is None:
        return None
    arrays, converted = kept
    now = [*final.coefs_, *final.intercepts_]
    current = len(now) == len(arrays) and all(
        a is b and not a.flags.writeable for a, b in zip(now, arrays, strict=True)
    )
    return converted if current else None


def temperature_of(distance: np.ndarray, a: float, b: float) -> np.ndarray:
    """exp(a) * distance ** b, the distance floored at a hundredth of the training median."""
    return np.exp(a + b * np.log(np.maximum(distance, 1e-2)))


def softmax(logits: np.ndarray) -> np.ndarray:
    z = logits - logits.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)
