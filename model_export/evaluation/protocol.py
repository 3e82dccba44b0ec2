"""The paper's evaluation protocol (Sec. IV): leave one garment per class out.

In iteration r the r-th item of every class is held out, a linear SVM is fitted on the other
items with C chosen by the same leave-one-item-per-class-out cross-validation run inside the
training items only, and the held-out configurations are classified. There are as many
iterations as items in the largest class, and every configuration is held out exactly once.

Accuracies are pooled over the held-out configurations of all iterations (every configuration
counts once): where classes have unequal item counts (the random-grasp set has four T-shirts
and three of everything else), the last iteration holds out a T-shirt only, and a plain mean of
per-iteration accuracies would give those few configurations a quarter of the weight. The
paper's figures agree with pooling: its Table I per-class accuracies weighted by the class sizes
give its overall 0.82, while their plain mean is 0.75. The per-iteration mean is kept as
``fold_mean``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.metrics import confusion_matrix

from model_export.bundles.svm import C_GRID, Split, choose_c, linear_svm
from model_export.bundles.wide import fit_model


@dataclass(frozen=True)
class ProtocolResult:
    """Accuracies (0-1) pooled over every held-out configuration, the row-normalised confusion
    matrix (rows true, columns predicted; its diagonal is ``per_class``), the C chosen in each
    iteration and the plain mean of the per-iteration accuracies."""

    classes: tuple[str, ...]
    overall: float
    per_class: dict[str, float]
    confusion: np.ndarray
    chosen_c: tuple[float, ...]
    fold_mean: float


def protocol_folds(labels: np.ndarray, items: np.ndarray) -> list[np.ndarray]:
    """Fold r holds the r-th item (sorted ids) of every class that has one."""
    per_class = {c: sorted(set(items[labels == c])) for c in np.unique(labels)}
    n_folds = max(len(v) for v in per_class.values())
    folds = []
    for r in range(n_folds):
        held = {v[r] for v in per_class.values() if r < len(v)}
        folds.append(np.isin(items, list(held)))
    return folds


def protocol_splits(labels: np.ndarray, items: np.ndarray) -> list[Split]:
    """`protocol_folds` as (train, test) index arrays, for `choose_c`."""
    return [(np.flatnonzero(~f), np.flatnonzero(f)) for f in protocol_folds(labels, items)]


def score_folds(
    classes: tuple[str, ...],
    truths: list[np.ndarray],
    predictions: list[np.ndarray],
    chosen_c: tuple[float, ...] = (),
) -> ProtocolResult:
    """Pool the held-out predictions of every fold into accuracies and a confusion matrix.

    Parameters
    ----------
    truths, predictions : one (S_r,) array of class names per fold.
    """
    truth, pred = np.concatenate(truths), np.concatenate(predictions)
    confusion = confusion_matrix(truth, pred, labels=list(classes), normalize="true")
    present = set(truth)
    per_class = {c: float(confusion[i, i]) if c in present else float("nan")
                 for i, c in enumerate(classes)}  # fmt: skip
    fold_mean = float(np.mean([(p == t).mean() for t, p in zip(truths, predictions, strict=True)]))
    return ProtocolResult(
        classes=classes,
        overall=float((pred == truth).mean()),
        per_class=per_class,
        confusion=confusion,
        chosen_c=chosen_c,
        fold_mean=fold_mean,
    )


def leave_one_garment_out(
    features: np.ndarray,
    labels: np.ndarray,
    items: np.ndarray,
    classes: tuple[str, ...],
    grid: tuple[float, ...] = C_GRID,
    model: Callable[[float], Any] | None = None,
) -> ProtocolResult:
    """Run the protocol.

    Parameters
    ----------
    features : (S, D) float32 feature per configuration.
    labels : (S,) class names.
    items : (S,) garment item ids (a configuration belongs to one item).
    classes : class order of the confusion matrix.
    grid : the C values the inner leave-one-out chooses from (one value: no inner search).
    model : an untrained classifier for a C (None: the paper's linear SVM).
    """
    truths, predictions, chosen = held_out_predictions(features, labels, items, grid, model)
    return score_folds(classes, truths, predictions, chosen)


def held_out_predictions(
    features: np.ndarray,
    labels: np.ndarray,
    items: np.ndarray,
    grid: tuple[float, ...] = C_GRID,
    model: Callable[[float], Any] | None = None,
) -> tuple[list[np.ndarray], list[np.ndarray], tuple[float, ...]]:
    """The protocol's folds, before pooling: per fold the held-out truths and predictions
    (in `protocol_folds` order, configurations in their order within a fold), and the C
    chosen in each. Arguments as `leave_one_garment_out`."""
    make = model or linear_svm
    truths, predictions, chosen = [], [], []
    for test in protocol_folds(labels, items):
        train = ~test
        if len(grid) == 1:
            C = grid[0]
        else:
            inner = protocol_splits(labels[train], items[train])
            C, _ = choose_c(features[train], labels[train], inner, grid)
        chosen.append(C)
        fitted = fit_model(make(C), features[train], labels[train])
        predictions.append(fitted.predict(features[test]))
        truths.append(labels[test])
    return truths, predictions, tuple(chosen)
