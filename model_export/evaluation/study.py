"""The evaluation as one function: select, fuse, featurise, run the protocols, write the report."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.features import encoder_features
from model_export.bundles.wide import make_model
from model_export.datasets.replicas import (
    DATASETS,
    MANIFEST_NAME,
    read_manifest,
    replica_configs,
    write_manifest,
)
from model_export.datasets.store import ReplicaConfig, chunk_tasks, run_tasks
from model_export.evaluation.baselines import (
    handcrafted_features,
    random_encoder_features,
)
from model_export.evaluation.calibration import calibration_protocol, plot_reliability
from model_export.evaluation.clouds import CaptureSettings, FusedSet, fuse_all
from model_export.evaluation.clouds import _entry_path as cache_entry
from model_export.evaluation.cost import FULL_CONFIGS, CaptureCost, capture_cost, full_run_estimate
from model_export.evaluation.default_bundle import write_default_bundle
from model_export.evaluation.depth_cnn import depth_cnn_protocol
from model_export.evaluation.protocol import leave_one_garment_out
from model_export.evaluation.report import (
    paper_numbers,
    plot_confusions,
    result_json,
    write_json,
    write_markdown,
)
from model_export.evaluation.selection import select_configs, stored_only
from model_export.evaluation.settings import EvaluationSettings
from model_export.evaluation.transfer import distances_used, paired, sensor_transfer
from model_export.garments.hanging import GARMENT_CLASSES
from service.bundle import load_bundle

EVALUATIONS = {
    "random_grasp": ("random_grasp",),
    "lowest_point": ("lowest_point",),
    "mixed": ("lowest_point", "unfolding_point"),
}


def selected(s: EvaluationSettings, dataset: str, per_item: int | None) -> list[ReplicaConfig]:
    """The configurations of one dataset to evaluate: with ``s.hang_missing`` all those
    selected (`hang` makes the missing ones), else only the selected ones the store holds."""
    manifest = s.replicas_root / MANIFEST_NAME
    if s.hang_missing and not manifest.exists():
        write_manifest([c for d in DATASETS for c in replica_configs(d)], manifest)
    if not manifest.exists():
        raise FileNotFoundError(
            f"{manifest} does not exist: synthesise the replicas (python -m model_export."
            "replicas) or pass --hang-missing"
        )
    configs = [c for c in read_manifest(manifest) if c.dataset == dataset]
    if not s.hang_missing:
        configs = stored_only(configs, s.replicas_root)
    return select_configs(configs, s.items_per_class, per_item)


def hang(s: EvaluationSettings, configs: list[ReplicaConfig]) -> None:
    """Hang (in one pool) the configurations the store lacks, through the replica store."""
    unique = list({(c.dataset, c.index): c for c in configs}.values())
    tasks = chunk_tasks(s.replicas_root, unique)
    if tasks:
        run_tasks(s.replicas_root, tasks, s.workers)


def recipe_of(s: EvaluationSettings) -> dict[str, Any] | None:
    """The recipe bundle's {descriptors, model, C} (bundles.wide writes it), or None."""
    if s.recipe_bundle is None:
        return None
    manifest = json.loads((s.recipe_bundle / "bundle.json").read_text())
    recipe: dict[str, Any] = dict(manifest["provenance"]["classifier"]["recipe"])
    # How the bundle draws the encoder's cloud (one draw when it names no test-time sampling).
    prep = manifest["preprocessing"]
    recipe["test_time_samples"] = int(prep.get("test_time_samples", 1))
    recipe["test_time_turns"] = bool(prep.get("test_time_turns", False))
    return recipe


def recipe_preprocessing(prep: Any, recipe: dict[str, Any]) -> Any:
    """The evaluated bundle's preprocessing, drawing and describing the cloud as the recipe
    bundle does (`recipe_of`)."""
    return replace(prep, descriptors=tuple(recipe["descriptors"]),
                   test_time_samples=recipe["test_time_samples"],
                   test_time_turns=recipe["test_time_turns"])  # fmt: skip


def features_of(
    fused: FusedSet, s: EvaluationSettings, encoder, prep, recipe: dict[str, Any] | None
) -> tuple[dict, dict]:
    """Every method's (S, D) features (the recipe's, `recipe_of`, when there is one: with the
    recipe bundle's own encoder, which may be the evaluated one quantised), and the seconds per
    configuration each took."""
    seconds: dict[str, float] = {}
    t = time.perf_counter()
    out = {"ours": encoder_features(fused.clouds, encoder, prep)}
    seconds["ours"] = time.perf_counter() - t
    if recipe is not None:
        assert s.recipe_bundle is not None  # recipe_of read it
        t = time.perf_counter()
        served = load_bundle(s.recipe_bundle, threads=1).encoder  # sha256 checked
        out["default_recipe"] = encoder_features(
            fused.clouds, served, recipe_preprocessing(prep, recipe)
        )
        seconds["default_recipe"] = time.perf_counter() - t
    t = time.perf_counter()
    out.update(handcrafted_features(fused.clouds, prep))
    seconds["fpfh+d2"] = time.perf_counter() - t
    t = time.perf_counter()
    out["random_encoder"] = random_encoder_features(fused.clouds, prep, s.seed)
    seconds["random_encoder"] = time.perf_counter() - t
    n = max(1, len(fused.configs))
    return out, {k: v / n for k, v in seconds.items()}


def svm_protocols(
    features: dict[str, np.ndarray],
    labels: np.ndarray,
    items: np.ndarray,
    datasets: np.ndarray,
    workers: int,
    recipe: dict[str, Any] | None = None,
) -> tuple[dict[str, dict], dict[str, Any]]:
    """Every SVM method's protocol result and the calibration of ours, per evaluation.

    The (evaluation, method) runs are independent, so they share ``workers`` processes
    (liblinear fits on one core each); with one worker they run in this process.
    """
    from joblib import Parallel, delayed

    tasks, keys = [], []
    for name, sources in EVALUATIONS.items():
        idx = np.flatnonzero(np.isin(datasets, sources))
        y, g = labels[idx], items[idx]
        classes = tuple(c for c in GARMENT_CLASSES if c in set(y))
        for method, f in features.items():
            if method == "default_recipe" and recipe is not None:
                # The recipe as shipped: its model and C, fitted on the other garments.
                model = partial(make_model, str(recipe["model"]))
                c_fixed = (float(recipe["C"]),)
                tasks.append(delayed(leave_one_garment_out)(f[idx], y, g, classes, c_fixed, model))
            else:
                tasks.append(delayed(leave_one_garment_out)(f[idx], y, g, classes))
            keys.append((name, method))
        tasks.append(delayed(calibration_protocol)(features["ours"][idx], y, g, classes))
        keys.append((name, "calibration"))
    done = Parallel(n_jobs=max(1, workers))(tasks)
    results: dict[str, dict] = {name: {} for name in EVALUATIONS}
    calibrations: dict[str, Any] = {}
    for (name, method), out in zip(keys, done, strict=True):
        if method == "calibration":
            calibrations[name] = out
        else:
            results[name][method] = out
    return results, calibrations


def _counts(labels: np.ndarray, items: np.ndarray) -> dict[str, Any]:
    per_class = {c: len(set(items[labels == c])) for c in GARMENT_CLASSES if (labels == c).any()}
    return {"configurations": int(len(labels)), "items": len(set(items)),
            "items_per_class": per_class}  # fmt: skip


def evaluate(s: EvaluationSettings, command: str) -> dict[str, Any]:
    """Run everything and write reports/evaluation.{json,md} and the figures."""
    started = time.perf_counter()
    bundle = load_bundle(s.bundle_dir, threads=1)
    prep = bundle.preprocessing
    configs = [c for d in DATASETS for c in selected(s, d, s.configs_per_item)]
    transfer_configs = selected(s, s.transfer_dataset, s.transfer_configs_per_item)
    if s.hang_missing:
        hang(s, configs + transfer_configs)
    stages: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal clock
        stages[stage] = round(time.perf_counter() - clock, 1)
        clock = time.perf_counter()
        print(f"{stage.replace('_', ' ')}: {stages[stage]:.0f} s", flush=True)

    cache_dir = s.cache_root / s.capture.tag(prep)
    rendered = sum(not cache_entry(cache_dir, c).exists() for c in configs)
    fused = fuse_all(configs, s.replicas_root, s.capture, prep, s.cache_root, s.workers)
    lap("render_and_fuse")
    recipe = recipe_of(s)
    features, feature_s = features_of(fused, s, bundle.encoder, prep, recipe)
    lap("features")
    datasets = np.array([c.dataset for c in fused.configs])
    labels, items = fused.labels, fused.items

    results, calibrations = svm_protocols(features, labels, items, datasets, s.workers,
                                          recipe)  # fmt: skip
    lap("svm_protocols_and_calibration")
    svm_s = stages["svm_protocols_and_calibration"]
    cnn_cost = []
    # The CNN folds run one after another, each on every core.
    cnn_settings = replace(s.depth_cnn, threads=max(1, s.workers))
    for name, sources in EVALUATIONS.items():
        idx = np.flatnonzero(np.isin(datasets, sources))
        y, g = labels[idx], items[idx]
        classes = tuple(c for c in GARMENT_CLASSES if c in set(y))
        cnn = depth_cnn_protocol([fused.view_depth_m[i] for i in idx], y, g, classes, cnn_settings)
        results[name]["depth_cnn"] = cnn.result
        cnn_cost += list(zip(cnn.train_s_per_fold, cnn.train_views_per_fold, strict=True))
    order = [m for m in ("ours", "default_recipe", "fpfh", "d2", "random_encoder", "depth_cnn")
             if m in next(iter(results.values()))]  # fmt: skip
    results = {n: {m: r[m] for m in order} for n, r in results.items()}
    lap("depth_cnn")

    transfer, transfer_sets = _transfer(s, transfer_configs, bundle.encoder, prep)
    lap("sensor_transfer")
    measured = [(fused, s.capture), *transfer_sets]
    cost = capture_cost(measured)
    cnn_s, cnn_views = np.array(cnn_cost).sum(0)
    cnn_s_per_view_epoch = float(cnn_s / max(1.0, cnn_views * s.depth_cnn.epochs))
    svm_s_per_config = svm_s / max(1, len(fused.configs))
    estimate = _estimate(cost, feature_s, cnn_s_per_view_epoch)
    full = CaptureSettings()
    figures = {n: plot_confusions(n, r, s.reports_dir / "figures" / f"confusion_{n}.png")
               for n, r in results.items()}  # fmt: skip
    figures["reliability"] = plot_reliability(
        calibrations, s.reports_dir / "figures" / "reliability.png"
    )
    report: dict[str, Any] = {
        "data": "synthetic replicas of the paper's datasets (model_export.datasets.replicas); "
        "the paper's "
        "numbers under 'paper' are from real ASUS Xtion data",
        "command": command,
        "bundle": {"id": bundle.bundle_id, "encoder_note": _encoder_note(bundle.manifest)},
        "default_recipe": recipe,
        "settings": _settings_json(s),
        "counts": {
            n: _counts(labels[np.isin(datasets, src)], items[np.isin(datasets, src)])
            for n, src in EVALUATIONS.items()
        },  # fmt: skip
        **{n: {m: result_json(r) for m, r in res.items()} for n, res in results.items()},
        "ece": {
            n: {"ece": round(c.ece, 4), "accuracy": round(c.accuracy, 4), "n": int(len(c.truth))}
            for n, c in calibrations.items()
        },  # fmt: skip
        "sensor_transfer": transfer,
        "paper": paper_numbers(),
        "compute": {
            "workers": s.workers,
            "total_s": round(time.perf_counter() - started, 1),
            "stages_s": stages,
            "configurations_rendered_this_run": int(rendered),
            "configurations_from_cache": int(len(configs) - rendered),
            "per_config_s": {
                "render_per_view_megapixel": round(cost.render_s_per_view_mpx, 4),
                "segment_fuse_per_view": round(cost.fuse_s_per_view, 4),
                "render_fuse_at_full_settings": {
                    d: round(cost.config_s(v, full), 2) for d, (_, v) in FULL_CONFIGS.items()
                },
                "features": {k: round(v, 4) for k, v in feature_s.items()},
                "svm_protocols": round(svm_s_per_config, 4),
                "depth_cnn_per_view_epoch": round(cnn_s_per_view_epoch, 5),
            },
            "measured_on_configurations": cost.n_measured,
            "full_settings": f"{full.width_px}x{full.height_px}, all views",
            "full_run_estimate": estimate,
        },
    }
    if s.bundle_out is not None:
        t_bundle = time.perf_counter()
        report["default_bundle"] = {
            "path": str(s.bundle_out),
            **write_default_bundle(bundle, s.bundle_dir, s.bundle_out, features["ours"], labels,
                                   items, datasets, bundle_summary(report), s.extra_sets),
            "fit_s": round(time.perf_counter() - t_bundle, 1),
        }  # fmt: skip
        lap("default_bundle")
    report["compute"]["total_s"] = round(time.perf_counter() - started, 1)
    write_json(report, s.reports_dir / "evaluation.json")
    write_markdown(report, results, s.reports_dir / "evaluation.md", figures)
    return report


def _estimate(
    cost: CaptureCost,
    feature_s: dict[str, float],
    cnn_s_per_view_epoch: float,
) -> dict[str, float]:
    """Hours of the full run (`EvaluationSettings()` defaults) from this run's measurements."""
    full = EvaluationSettings()
    return full_run_estimate(
        cost,
        full.capture,
        feature_s_per_config=sum(feature_s.values()),
        # Seconds per view and epoch do not depend on the epochs or strides of this run.
        cnn_s_per_view_epoch=cnn_s_per_view_epoch,
        cnn_train_views_stride=full.depth_cnn.train_views_stride,
        cnn_epochs=full.depth_cnn.epochs,
        transfer=(full.transfer_dataset, full.transfer_configs_per_item or 40,
                  full.transfer_source, full.transfer_target),
        workers=full.workers,
    )  # fmt: skip


def _transfer(
    s: EvaluationSettings, configs: list[ReplicaConfig], encoder, prep
) -> tuple[dict[str, Any], list]:
    source = fuse_all(configs, s.replicas_root, s.transfer_source, prep, s.cache_root, s.workers)
    target = fuse_all(configs, s.replicas_root, s.transfer_target, prep, s.cache_root, s.workers)
    i, j = paired(source, target)
    labels, items = source.labels[i], source.items[i]
    classes = tuple(c for c in GARMENT_CLASSES if c in set(labels))
    methods = {}
    for name, fn in (
        ("ours", lambda cl: encoder_features(cl, encoder, prep)),
        ("fpfh", lambda cl: handcrafted_features(cl, prep)["fpfh"]),
    ):
        r = sensor_transfer(fn([source.clouds[k] for k in i]), fn([target.clouds[k] for k in j]),
                            labels, items, classes)  # fmt: skip
        methods[name] = {
            "source_in_domain": round(r.source_in_domain.overall, 4),
            "target_in_domain": round(r.target_in_domain.overall, 4),
            "source_to_target": round(r.source_to_target.overall, 4),
            "drop": round(r.drop, 4),
        }
    out = {
        "dataset": s.transfer_dataset,
        "configurations": int(len(i)),
        "source": distances_used(source, s.transfer_source),
        "target": distances_used(target, s.transfer_target),
        "methods": methods,
    }
    return out, [(source, s.transfer_source), (target, s.transfer_target)]


def bundle_summary(report: dict[str, Any]) -> dict[str, Any]:
    """The headline figures of an evaluation report, as the bundle manifest carries them."""
    return {
        "report": "reports/evaluation.json",
        "data": "synthetic replicas; leave-one-garment-out (paper Sec. IV)",
        "command": report["command"],
        "overall_accuracy": {
            n: {m: r["overall"] for m, r in report[n].items()} for n in EVALUATIONS
        },
        "ece": {n: v["ece"] for n, v in report["ece"].items()},
        "sensor_transfer": {
            "source": report["sensor_transfer"]["source"],
            "target": report["sensor_transfer"]["target"],
            "ours": report["sensor_transfer"]["methods"]["ours"],
        },
    }


def _encoder_note(manifest: dict[str, Any]) -> str:
    enc = manifest.get("provenance", {}).get("encoder", {})
    return (f"{enc.get('samples_seen', '?')} pretraining samples, "
            f"{enc.get('epochs_completed', '?')} full epochs")  # fmt: skip


def _settings_json(s: EvaluationSettings) -> dict[str, Any]:
    def plain(v: Any) -> Any:
        if isinstance(v, Path):
            return str(v)
        if isinstance(v, tuple | list):
            return [plain(x) for x in v]
        return v

    return {k: plain(v) for k, v in asdict(s).items()}
