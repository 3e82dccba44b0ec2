"""Measured per-configuration costs, and what the full replicas would take at full settings.

Ray casting scales with views x pixels and fusion with views, so a measurement at any settings
extrapolates to the full ones: render seconds per view-megapixel and fuse seconds per view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model_export.bundles.svm import C_GRID
from model_export.evaluation.clouds import CaptureSettings, FusedSet

FULL_CONFIGS = {"random_grasp": (758, 90), "lowest_point": (720, 40), "unfolding_point": (360, 40)}
# (configurations, protocol folds) of the three evaluations at full size.
FULL_EVALUATIONS = {"random_grasp": (758, 4), "lowest_point": (720, 6), "mixed": (1080, 6)}
# One LinearSVC fit on 512-D features costs about 1 s per 4,560 samples averaged over C_GRID: the
# full run of 2026-12-13 spent 190 s on 2 workers on every SVM protocol and calibration, which
# this model counts as 1.73 M sample-fits (the first guess, 1 s per 570 from non-separable
# random features, overestimated 8x). A reduced run's tiny fits say nothing about it.
SVM_S_PER_SAMPLE_512D = 1.0 / 4560


def svm_seconds(n_c: int = len(C_GRID), max_group_folds: int = 10) -> float:
    """Seconds of the full SVM protocols (ours and the random encoder) and the calibration.

    Protocol: per fold, n_c x (folds - 1) inner fits and one final fit; calibration
    (`model_export.bundles.svm.fit_svm`): per fold, n_c x 10 grouped-CV fits and about 6 more.
    """
    sample_fits = 0.0
    for n, f in FULL_EVALUATIONS.values():
        train = n * (f - 1) / f
        protocol = f * (n_c * (f - 1) * train * (f - 2) / (f - 1) + train)
        inner = (max_group_folds - 1) / max_group_folds
        calibration = f * (n_c * max_group_folds * inner * train + 6 * train)
        sample_fits += 2 * protocol + calibration
    return sample_fits * SVM_S_PER_SAMPLE_512D


@dataclass(frozen=True)
class CaptureCost:
    """Seconds per view-megapixel of rendering and per view of segmentation and fusion."""

    render_s_per_view_mpx: float
    fuse_s_per_view: float
    n_measured: int

    def config_s(self, n_views: int, settings: CaptureSettings) -> float:
        """Seconds to render and fuse one configuration of n_views views at these settings."""
        mpx = settings.width_px * settings.height_px / 1e6
        views = max(1, n_views // settings.views_stride)
        return views * (self.render_s_per_view_mpx * mpx + self.fuse_s_per_view)


def capture_cost(fused: list[tuple[FusedSet, CaptureSettings]]) -> CaptureCost:
    """Fit the per-view costs on every cached configuration (timings are kept in the cache)."""
    render, fuse = [], []
    for fs, settings in fused:
        mpx = settings.width_px * settings.height_px / 1e6
        render += list(fs.render_s / (fs.n_views * mpx))
        fuse += list(fs.fuse_s / fs.n_views)
    return CaptureCost(float(np.median(render)), float(np.median(fuse)), len(render))


def full_run_estimate(
    capture: CaptureCost,
    full: CaptureSettings,
    feature_s_per_config: float,
    cnn_s_per_view_epoch: float,
    cnn_train_views_stride: int,
    cnn_epochs: int,
    transfer: tuple[str, int, CaptureSettings, CaptureSettings] | None,
    workers: int,
) -> dict[str, float]:
    """Hours the full evaluation takes: rendering and fusion run on ``workers`` processes, the
    features in one, the CNN folds on all cores and the SVM protocols (`svm_seconds`) shared
    among ``workers`` processes.

    ``transfer`` is (dataset, configurations per item used, source settings, target settings).
    """
    render_s = sum(n * capture.config_s(v, full) for n, v in FULL_CONFIGS.values()) / workers
    n_configs = sum(n for n, _ in FULL_CONFIGS.values())
    features_s = n_configs * feature_s_per_config
    # f folds, each training on (f - 1) / f of the n configurations.
    views = {"random_grasp": 90, "lowest_point": 40, "mixed": 40}
    cnn_views = sum(n * (f - 1) * views[d] / cnn_train_views_stride
                    for d, (n, f) in FULL_EVALUATIONS.items())  # fmt: skip
    cnn_s = cnn_views * cnn_epochs * cnn_s_per_view_epoch
    transfer_s = 0.0
    if transfer is not None:
        dataset, per_item, source, target = transfer
        n_total, n_views = FULL_CONFIGS[dataset]
        items = 24 if dataset != "random_grasp" else 16
        n = min(n_total, items * per_item)
        transfer_s = n * (capture.config_s(n_views, source) + capture.config_s(n_views, target))
        transfer_s = transfer_s / workers + 2 * n * feature_s_per_config
    hours = {
        "render_and_fuse_h": render_s / 3600,
        "features_h": features_s / 3600,
        "depth_cnn_h": cnn_s / 3600,
        "sensor_transfer_h": transfer_s / 3600,
        "svm_protocols_h": svm_seconds() / workers / 3600,
    }
    hours["total_h"] = sum(hours.values())
    return {k: round(v, 2) for k, v in hours.items()}
