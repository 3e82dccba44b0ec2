"""The evaluation end to end in its reduced mode, and its parts against oracles."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from model_export.bundles.scoring import expected_calibration_error
from model_export.datasets.replicas import replica_configs
from model_export.evaluation.protocol import score_folds
from model_export.evaluation.run import main, parse_settings
from model_export.evaluation.selection import select_configs

REPO = Path(__file__).resolve().parents[3]
METHODS = ("ours", "default_recipe", "fpfh", "d2", "random_encoder", "depth_cnn")


CHECK_SET = REPO / "data" / "garment_sets" / "garments_first.npz"


def _argv(root: Path, reports: str, *extra: str) -> list[str]:
    return [
        "--reduced",
        "--hang-missing",
        "--replicas", str(root / "replicas"),
        "--cache", str(root / "cache"),
        "--reports", str(root / reports),
        "--bundle", str(REPO / "bundles" / "paper"),
        *extra,
    ]  # fmt: skip


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, dict]:
    """One reduced evaluation: 3 items per class hung into a fresh store, 1 configuration each,
    writing its evaluated bundle beside the reports."""
    root = tmp_path_factory.mktemp("evaluation")
    extra = ("--bundle-out", str(root / "bundle"), "--extra-sets", str(CHECK_SET))
    return root, main(_argv(root, "reports", *extra))


@pytest.mark.slow
def test_the_written_bundle_has_the_evaluated_encoder_and_an_svm_on_every_capture(run):
    from service.bundle import load_bundle
    from service.pipeline.flow import cloud_feature

    root, report = run
    bundle = load_bundle(root / "bundle", threads=1)  # verifies every file's sha256
    evaluated = REPO / "bundles" / "paper"
    assert (root / "bundle" / "encoder.onnx").read_bytes() == (
        evaluated / "encoder.onnx"
    ).read_bytes()
    provenance = bundle.manifest["provenance"]
    counts = report["counts"]
    fitted = provenance["classifier"]
    replica_captures = counts["random_grasp"]["configurations"] + counts["mixed"]["configurations"]
    assert sum(fitted["replica_datasets"].values()) == replica_captures
    assert fitted["configurations"] == replica_captures + 90  # and the extra set's 90 captures
    assert set(fitted["replica_datasets"]) == {"random_grasp", "lowest_point", "unfolding_point"}
    assert provenance["evaluation"]["overall_accuracy"] == {
        d: {m: report[d][m]["overall"] for m in METHODS}
        for d in ("random_grasp", "lowest_point", "mixed")
    }
    assert provenance["evaluation"]["ece"] == {d: v["ece"] for d, v in report["ece"].items()}
    check = fitted["checks"]["replica_svm_on_extra_sets"]
    assert check["configurations"] == 90 and 0.0 <= check["overall"] <= 1.0
    # With one extra set, holding it out leaves the replicas only: the two checks agree.
    (held_out,) = fitted["checks"]["cross_check_each_extra_set_held_out"].values()
    assert held_out == check
    # The bundle serves: a cloud of the check set gets probabilities over the five classes.
    from model_export.datasets.garment_set import load_set

    _, clouds = load_set(CHECK_SET)
    p = bundle.classifier.probabilities(
        cloud_feature(clouds[0], bundle.encoder, bundle.preprocessing)[None]
    )
    assert p.shape == (1, 5) and p.sum() == pytest.approx(1.0)
    assert report["default_bundle"]["C"] == fitted["C"]


def test_the_reduced_mode_writes_no_bundle_unless_asked_and_the_full_run_rewrites_its_own():
    reduced = parse_settings(["--reduced"])
    assert reduced.bundle_out is None and reduced.extra_sets == ()
    full = parse_settings(["--bundle", "some/bundle"])
    assert full.bundle_out == Path("some/bundle")
    assert parse_settings([]).bundle_out == Path("bundles/paper")


@pytest.mark.slow
def test_every_accuracy_in_the_report_is_a_number_between_0_and_1(run):
    root, _ = run
    report = json.loads((root / "reports" / "evaluation.json").read_text())
    for dataset in ("random_grasp", "lowest_point", "mixed"):
        assert set(report[dataset]) == set(METHODS)
        for method in METHODS:
            r = report[dataset][method]
            assert 0.0 <= r["overall"] <= 1.0
            expected = {"pants", "shorts", "shirt", "tshirt"} | (
                {"towel"} if dataset == "random_grasp" else set()
            )
            assert set(r["per_class"]) == expected
            assert all(0.0 <= v <= 1.0 for v in r["per_class"].values())
            rows = np.array(r["confusion"])
            np.testing.assert_allclose(rows.sum(1), 1.0, atol=1e-3)
        assert 0.0 <= report["ece"][dataset]["ece"] <= 1.0
    transfer = report["sensor_transfer"]
    for v in transfer["methods"].values():
        assert 0.0 <= v["source_to_target"] <= 1.0
    # sample_rig only ever moves the camera back from the requested distance.
    for sensor in ("source", "target"):
        s = transfer[sensor]
        assert s["actual_distance_m_min"] >= s["requested_distance_m"] - 1e-6
    assert report["counts"]["random_grasp"]["items_per_class"] == dict.fromkeys(
        ("pants", "shorts", "shirt", "tshirt", "towel"), 3
    )
    assert report["compute"]["full_run_estimate"]["total_h"] > 0


@pytest.mark.slow
def test_the_markdown_says_the_data_are_synthetic_and_shows_the_papers_numbers(run):
    root, _ = run
    md = (root / "reports" / "evaluation.md").read_text()
    assert "**The data are synthetic.**" in md
    assert "| paper (real data) | RF+dCNN [10] | 0.56 | 0.67 | 0.88 | 0.90 | 0.78 | 0.82 |" in md
    for name in ("confusion_random_grasp", "confusion_lowest_point", "confusion_mixed",
                 "reliability"):  # fmt: skip
        png = root / "reports" / "figures" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"figures/{name}.png" in md


@pytest.mark.slow
def test_random_weights_give_other_features_than_the_trained_bundle_encoder(run):
    from model_export.bundles.features import encoder_features
    from model_export.evaluation.baselines import random_encoder_features
    from model_export.evaluation.clouds import fuse_all
    from service.bundle import load_bundle

    root, _ = run
    bundle = load_bundle(REPO / "bundles" / "paper", threads=1)
    assert bundle.manifest["provenance"]["encoder"]["samples_seen"] > 0
    s = parse_settings(_argv(root, "unused"))
    configs = select_configs(replica_configs("random_grasp"), 1, 1)[:3]
    fused = fuse_all(configs, s.replicas_root, s.capture, bundle.preprocessing, s.cache_root, 1)
    ours = encoder_features(fused.clouds, bundle.encoder, bundle.preprocessing)
    random = random_encoder_features(fused.clouds, bundle.preprocessing, seed=0)
    assert ours.shape == random.shape == (3, 512)
    assert np.abs(ours - random).max() > 1e-2
    again = random_encoder_features(fused.clouds, bundle.preprocessing, seed=0)
    np.testing.assert_array_equal(random, again)


@pytest.mark.slow
def test_a_second_run_with_the_same_seed_gives_the_same_report(run):
    root, first = run
    # Re-render one configuration too, so the renderer's determinism is part of the claim.
    entry = next((root / "cache").glob("160x120-stride4-framed-*/random_grasp/*.npz"))
    entry.unlink()
    second = main(_argv(root, "reports-again"))
    assert entry.exists()
    for key in ("command", "settings", "compute"):
        first.pop(key), second.pop(key)
    first = {k: v for k, v in first.items() if k != "default_bundle"}  # only the first wrote one
    assert json.dumps(first, sort_keys=True) == json.dumps(second, sort_keys=True)


def test_scores_are_pooled_over_configurations_so_a_small_last_fold_weighs_what_it_holds():
    # Fold 1 holds 4 configurations (3 right), fold 2 a single T-shirt (wrong), as the
    # random-grasp set's fourth T-shirt item makes a fourth fold of its own.
    classes = ("pants", "shirt", "tshirt")
    truths = [np.array(["pants", "pants", "shirt", "tshirt"]), np.array(["tshirt"])]
    preds = [np.array(["pants", "shirt", "shirt", "tshirt"]), np.array(["shirt"])]
    r = score_folds(classes, truths, preds)
    assert r.overall == pytest.approx(3 / 5)
    assert r.fold_mean == pytest.approx((3 / 4 + 0) / 2)
    assert r.per_class == pytest.approx({"pants": 0.5, "shirt": 1.0, "tshirt": 0.5})
    np.testing.assert_allclose(r.confusion, [[0.5, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.5, 0.5]])


def test_ece_is_zero_when_confidence_equals_accuracy_and_the_gap_otherwise():
    # 10 predictions at confidence 0.8, 8 of them right: perfectly calibrated.
    p = np.tile([0.8, 0.2], (10, 1))
    truth = np.array([0] * 8 + [1] * 2)
    ece, *_ = expected_calibration_error(p, truth)
    assert ece == pytest.approx(0.0)
    # The same confidence with only half right is over-confident by 0.3.
    ece, _, conf, acc, count = expected_calibration_error(p, np.array([0] * 5 + [1] * 5))
    assert ece == pytest.approx(0.3)
    assert count.sum() == 10 and np.nanmax(conf) == pytest.approx(0.8)


def test_selection_takes_items_per_class_and_spreads_configurations_over_an_item():
    configs = select_configs(replica_configs("lowest_point"), items_per_class=2, configs_per_item=2)
    assert len(configs) == 4 * 2 * 2
    shorts = [c for c in configs if c.item_id == "lp-shorts-0"]
    # Shorts have two lowest-point families of 20: a spread selection sees both.
    assert sorted(c.lowest_point for c in shorts) == [0, 1]


def test_the_default_recipe_is_run_as_its_bundle_draws_the_cloud(tmp_path):
    from dataclasses import replace

    from model_export.evaluation.report import recipe_sentence
    from model_export.evaluation.settings import EvaluationSettings
    from model_export.evaluation.study import recipe_of

    manifest = json.loads((REPO / "bundles" / "default" / "bundle.json").read_text())
    shipped = manifest["preprocessing"]
    recipe = recipe_of(EvaluationSettings(recipe_bundle=REPO / "bundles" / "default"))
    assert recipe is not None
    assert recipe["test_time_samples"] == shipped.get("test_time_samples", 1)
    assert recipe["test_time_turns"] == shipped.get("test_time_turns", False)
    assert recipe["C"] == manifest["provenance"]["classifier"]["recipe"]["C"]
    # A bundle that names no test-time sampling is run on one draw, and the report says so.
    for key in ("test_time_samples", "test_time_turns"):
        manifest["preprocessing"].pop(key, None)
    (tmp_path / "bundle.json").write_text(json.dumps(manifest))
    one = recipe_of(replace(EvaluationSettings(), recipe_bundle=tmp_path))
    assert one is not None and (one["test_time_samples"], one["test_time_turns"]) == (1, False)
    assert "one draw of the cloud" in recipe_sentence(one)
    four = {**one, "test_time_samples": 4, "test_time_turns": True}
    assert "averaged over 4 draws of the cloud, turned" in recipe_sentence(four)
    assert recipe_of(replace(EvaluationSettings(), recipe_bundle=None)) is None
