"""Fit the garment classifier: LinearSVC (one-vs-rest, squared hinge), C by grouped CV,
probabilities calibrated with sigmoids fitted on held-out items."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.calibration import CalibratedClassifierCV
from sklearn.model_selection import GroupKFold, LeaveOneGroupOut, StratifiedGroupKFold
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import LinearSVC

C_GRID = (0.0001, 0.0003, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0)


@dataclass(frozen=True)
class SvmFit:
    """The calibrated classifier and how its C was chosen."""

    estimator: CalibratedClassifierCV
    C: float
    cv_accuracy: dict[float, float]


def linear_svm(C: float) -> Pipeline:
    """Standardised features into a one-vs-rest squared-hinge linear SVM."""
    return make_pipeline(
        StandardScaler(),
        LinearSVC(
            C=C,
            loss="squared_hinge",
            multi_class="ovr",
            dual="auto",
            max_iter=20000,
            random_state=0,
        ),
    )


Split = tuple[np.ndarray, np.ndarray]


def item_splits(labels: np.ndarray, groups: np.ndarray, max_splits: int = 10) -> list[Split]:
    """Leave one item out when there are at most `max_splits` items, else grouped K folds."""
    n_groups = len(np.unique(groups))
    if n_groups <= max_splits:
        return list(LeaveOneGroupOut().split(labels, labels, groups))
    return list(GroupKFold(n_splits=max_splits).split(labels, labels, groups))


def choose_c(
    features: np.ndarray,
    labels: np.ndarray,
    splits: list[Split],
    grid: tuple[float, ...] = C_GRID,
) -> tuple[float, dict[float, float]]:
    """The C of `grid` with the best accuracy pooled over the held-out part of every split
    (train, test index arrays); ties go to the earlier C. A split whose training part lacks a
    class, or whose test part is empty, is skipped. Returns C and the accuracy of every C."""
    classes = np.unique(labels)
    usable = [
        (tr, te) for tr, te in splits if len(te) and len(np.unique(labels[tr])) == len(classes)
    ]
    scores: dict[float, float] = {}
    for C in grid:
        correct = total = 0
        for tr, te in usable:
            model = linear_svm(C).fit(features[tr], labels[tr])
            correct += int((model.predict(features[te]) == labels[te]).sum())
            total += len(te)
        scores[C] = correct / max(total, 1)
    best = grid[int(np.argmax([scores[C] for C in grid]))]
    return best, scores


def fit_svm(
    features: np.ndarray, labels: np.ndarray, groups: np.ndarray, grid: tuple[float, ...] = C_GRID
) -> SvmFit:
    """Choose C by item-grouped CV, then fit a sigmoid-calibrated SVM on all the data.

    Parameters
    ----------
    features : (S, 512) float32 encoder features.
    labels : (S,) class names.
    groups : (S,) garment item ids: no item is in both a fold's training and test part.
    """
    C, scores = choose_c(features, labels, item_splits(labels, groups), grid)
    n_splits = int(min(5, min(len(np.unique(groups[labels == c])) for c in np.unique(labels))))
    cv: list[Split] | int
    if n_splits >= 2:
        cv = list(StratifiedGroupKFold(n_splits=n_splits).split(features, labels, groups))
    else:
        cv = 3
    estimator = CalibratedClassifierCV(linear_svm(C), method="sigmoid", cv=cv)
    estimator.fit(features, labels)
    return SvmFit(estimator=estimator, C=C, cv_accuracy=scores)
