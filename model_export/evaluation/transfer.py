"""Sensor transfer: fit on captures of one camera distance and resolution, test on another.

The same stored meshes are re-rendered with the camera at a fixed distance
(`model_export.evaluation.clouds.render_at_distance`); `sample_rig` pushes the camera back in
5 cm steps where the garment would not fit the image, so the distances actually used are
reported beside the requested ones. Under the protocol's folds the SVM is fitted on the source
captures of the training items (with the C the protocol chose on them) and tested on the
held-out items' captures from the source sensor (in domain) and from the target sensor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model_export.bundles.svm import C_GRID, linear_svm
from model_export.evaluation.clouds import CaptureSettings, FusedSet
from model_export.evaluation.protocol import (
    ProtocolResult,
    leave_one_garment_out,
    protocol_folds,
    score_folds,
)


@dataclass(frozen=True)
class TransferResult:
    """Accuracies (0-1) of one feature: in domain on each sensor and across them."""

    source_in_domain: ProtocolResult
    target_in_domain: ProtocolResult
    source_to_target: ProtocolResult

    @property
    def drop(self) -> float:
        """Accuracy lost by testing on the target sensor instead of the source sensor."""
        return self.source_in_domain.overall - self.source_to_target.overall


def paired(source: FusedSet, target: FusedSet) -> tuple[np.ndarray, np.ndarray]:
    """Indices into source and target of the configurations both could fuse, in one order."""
    where = {(c.dataset, c.index): j for j, c in enumerate(target.configs)}
    pairs = [(i, where[(c.dataset, c.index)]) for i, c in enumerate(source.configs)
             if (c.dataset, c.index) in where]  # fmt: skip
    src, tgt = zip(*pairs, strict=True) if pairs else ((), ())
    return np.array(src, dtype=int), np.array(tgt, dtype=int)


def sensor_transfer(
    source_features: np.ndarray,
    target_features: np.ndarray,
    labels: np.ndarray,
    items: np.ndarray,
    classes: tuple[str, ...],
    grid: tuple[float, ...] = C_GRID,
) -> TransferResult:
    """Run the three evaluations on paired (S, D) features of the same configurations."""
    source = leave_one_garment_out(source_features, labels, items, classes, grid)
    target = leave_one_garment_out(target_features, labels, items, classes, grid)
    truths, preds = [], []
    folds = protocol_folds(labels, items)
    for test, C in zip(folds, source.chosen_c, strict=True):
        model = linear_svm(C).fit(source_features[~test], labels[~test])
        preds.append(model.predict(target_features[test]))
        truths.append(labels[test])
    across = score_folds(classes, truths, preds, source.chosen_c)
    return TransferResult(source, target, across)


def distances_used(fused: FusedSet, settings: CaptureSettings) -> dict[str, float | int | str]:
    """Requested and actual camera distances (metres) and the resolution of one sensor."""
    d = fused.distance_m
    return {
        "requested_distance_m": float(settings.distance_m or float("nan")),
        "actual_distance_m_mean": round(float(np.mean(d)), 3),
        "actual_distance_m_min": round(float(np.min(d)), 3),
        "actual_distance_m_max": round(float(np.max(d)), 3),
        "pushed_back_fraction": round(float(np.mean(d > (settings.distance_m or 0) + 1e-6)), 3),
        "resolution": f"{settings.width_px}x{settings.height_px}",
        "views": int(np.median(fused.n_views)),
    }
