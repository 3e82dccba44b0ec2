"""The default bundle's calibration: a temperature fitted on the predictions for families a
model never saw, folded into the logistic regression the service loads."""

from __future__ import annotations

import json

import numpy as np
import pytest

from model_export.bundles.scoring import ece_noise_floor, expected_calibration_error
from model_export.bundles.wide import (
    Candidate,
    calibration_options,
    fit_model,
    fit_recipe,
    fit_temperature,
    grid_of,
    held_out_calibration,
    make_model,
    previous_stopping_rule,
)
from service.pipeline.encoder import FEATURE_DIM


def _softmax(z: np.ndarray) -> np.ndarray:
    z = z - z.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def _families(seed: int = 0, per: int = 150) -> tuple:
    """Five classes in three families: well separated class means, each family shifted, so a
    strongly regularised logistic regression is under-confident on every one."""
    rng = np.random.default_rng(seed)
    means = rng.normal(0.0, 1.0, (5, FEATURE_DIM))
    x, y, fam = [], [], []
    for f in range(3):
        shift = rng.normal(0.0, 0.3, FEATURE_DIM)
        for c in range(5):
            x.append(means[c] + shift + rng.normal(0.0, 1.5, (per, FEATURE_DIM)))
            y += [f"class{c}"] * per
            fam += [f] * per
    fam_a = np.array(fam)
    groups = {f"family {f}": fam_a == f for f in range(3)}
    return np.concatenate(x), np.array(y), groups


def test_the_fitted_temperature_recovers_a_known_one():
    rng = np.random.default_rng(1)
    logits = rng.normal(0.0, 3.0, (4000, 5))
    truth = np.array([rng.choice(5, p=p) for p in _softmax(logits / 2.5)])
    assert fit_temperature(logits, truth) == pytest.approx(2.5, rel=0.1)


def test_a_temperature_only_rescales_the_logistic_regressions_logits():
    x, y, groups = _families()
    c = Candidate((), "logreg", 0.001)
    plain = make_model(c.model, c.C).fit(x, y)
    scaled = fit_recipe(x, y, groups, c, "temperature")
    t = scaled[-1].temperature_
    assert t < 1.0  # the regularised model is under-confident, the temperature sharpens it
    np.testing.assert_allclose(
        scaled.predict_proba(x), _softmax(plain.decision_function(x) / t), atol=1e-9
    )
    np.testing.assert_array_equal(scaled.predict(x), plain.predict(x))


def test_on_held_out_families_the_temperature_is_better_calibrated_than_none():
    x, y, groups = _families()
    c = Candidate((), "logreg", 0.001)
    none = held_out_calibration(x, y, groups, c, "none")
    temp = held_out_calibration(x, y, groups, c, "temperature")
    assert np.mean([v["ece"] for v in temp.values()]) < np.mean([v["ece"] for v in none.values()])
    assert [v["accuracy"] for v in temp.values()] == [v["accuracy"] for v in none.values()]


def test_the_scoring_ece_is_zero_for_perfectly_calibrated_certainty():
    proba = np.eye(5)[np.arange(50) % 5]
    assert expected_calibration_error(proba, np.arange(50) % 5)[0] == pytest.approx(0.0)


def test_the_ece_noise_floor_is_what_chance_gives_a_calibrated_model():
    rng = np.random.default_rng(3)
    confidence = rng.uniform(0.3, 1.0, 64)
    mean, p90 = ece_noise_floor(confidence)
    assert 0.04 < mean < p90 < 0.25  # 64 samples: several points of ECE from chance alone
    big_mean, _ = ece_noise_floor(rng.uniform(0.3, 1.0, 20000))
    assert big_mean < 0.01


def test_a_turn_coverage_stopping_rule_outlives_a_refit_and_a_confidence_rule_does_not(tmp_path):
    path = tmp_path / "bundle.json"
    assert previous_stopping_rule(path) is None
    rule = {"min_turn_deg": 210.0, "min_top_probability": 0.0, "chosen_on": "own designs"}
    path.write_text(json.dumps({"stopping_rule": rule, "provenance": {"git_commit": "abc1234ff"}}))
    kept = previous_stopping_rule(path)
    assert kept is not None and kept["min_turn_deg"] == 210.0 and "abc1234" in kept["chosen_on"]
    path.write_text(json.dumps({"stopping_rule": {**rule, "min_top_probability": 0.8}}))
    assert previous_stopping_rule(path) is None


def _shard(root, k: int, n: int, fused: int | None = None) -> None:
    """A wide-set shard of n configurations (indices from k * n), `fused` of them fused."""
    from model_export.datasets.wide_set import FIELDS, _write_shard

    fused = n if fused is None else fused
    rows = [{"index": k * n + j, "q": np.full((4, 3), j, np.uint16),
             "bbox": np.array([[0, 0, 0], [1, 1, 1]], np.float32),
             "n_fused": int(j < fused), **{f: f"{f}{j}" for f in FIELDS}}
            for j in range(n)]  # fmt: skip
    root.mkdir(parents=True, exist_ok=True)
    _write_shard(root / f"shard-{k:05d}.npz", rows)


def test_rows_are_cached_per_shard_and_a_grown_set_computes_only_its_new_shards(tmp_path):
    from model_export.bundles.wide import per_shard

    root, folder = tmp_path / "wide", tmp_path / "cache"
    seen: list[int] = []

    def compute(clouds: list[np.ndarray]) -> np.ndarray:
        seen.append(len(clouds))
        return np.stack([c.mean(0) for c in clouds])

    _shard(root, 0, 3, fused=2)
    _shard(root, 1, 3)
    first, tags = per_shard(root, folder, None, compute)
    assert seen == [5] and first.shape == (5, 3)
    assert tags["index"].tolist() == [0, 1, 3, 4, 5]  # the unfused configuration is left out
    _shard(root, 2, 3)
    grown, tags = per_shard(root, folder, None, compute)
    assert seen == [5, 3], "only the new shard is computed"
    np.testing.assert_array_equal(grown[:5], first)
    assert tags["index"].tolist() == [0, 1, 3, 4, 5, 6, 7, 8]
    # The first shards only, from the cache.
    part, _ = per_shard(root, folder, 1, compute)
    assert seen == [5, 3] and part.shape == (2, 3)
    # A shard made again with other configurations is not read from a stale cache.
    _shard(root, 1, 3, fused=1)
    again, tags = per_shard(root, folder, None, compute)
    assert seen == [5, 3, 1] and len(again) == 6


def test_a_recorded_grid_is_taken_back_only_for_the_same_wide_set_and_without_an_mlp_row():
    rows = [{"candidate": "encoder logreg C=0.03", "held_out": {"g": 0.6}, "mean": 0.6},
            {"candidate": "encoder+size logreg C=0.1", "held_out": {"g": 0.7}, "mean": 0.7},
            {"candidate": "encoder+size mlp", "held_out": {"g": 0.8}, "mean": 0.8}]  # fmt: skip
    grid = {"descriptors": ["size"], "model": "logreg", "C": 0.1}
    fitted = {"configurations": 10, "candidates": rows, "grid": grid,
              "recipe": {**grid, "model": "mlp", "C": 0.0}}  # fmt: skip
    table, mean, best = grid_of({"provenance": {"classifier": fitted}}, 10)
    assert [r["candidate"] for r in table] == [r["candidate"] for r in rows[:2]]
    assert (best.descriptors, best.model, best.C, mean) == (("size",), "logreg", 0.1, 0.7)
    with pytest.raises(ValueError, match="configurations"):
        grid_of({"provenance": {"classifier": fitted}}, 11)
    grown = grid_of({"provenance": {"classifier": fitted}}, 11, other_set=True)  # asked for
    assert grown[2] == best and grown[1] == mean
    assert "temperature" not in calibration_options("mlp")
    assert calibration_options("svm") == ["sigmoid"]


def test_the_mlp_fits_a_fold_too_small_for_its_early_stopping_tenth_and_a_larger_fit_is_untouched():
    rng = np.random.default_rng(3)
    means = rng.normal(0.0, 2.0, (5, 8))
    y = np.array(["a", "b", "c", "d", "e"] * 2)  # 10 rows: a tenth holds one
    x = means[np.searchsorted(np.unique(y), y)] + rng.normal(0.0, 0.5, (10, 8))
    with pytest.raises(ValueError, match="validation set is too small"):  # sklearn alone
        make_model("mlp", 0.0).fit(x, y)
    model = make_model("mlp", 0.0)
    small = fit_model(model, x, y)
    assert small is not model and small[-1].validation_fraction == 0.15
    assert model[-1].validation_fraction == 0.1
    assert (small.predict(x) == y).mean() >= 0.8
    big_y = np.array(["a", "b", "c", "d", "e"] * 3)  # 15 rows: a tenth holds two
    big_x = means[np.searchsorted(np.unique(big_y), big_y)] + rng.normal(0.0, 0.5, (15, 8))
    big = make_model("mlp", 0.0)
    assert fit_model(big, big_x, big_y) is big and big[-1].early_stopping
