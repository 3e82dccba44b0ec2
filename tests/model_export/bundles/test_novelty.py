"""The novelty temperature: less sure away from the training features, the answers unchanged."""

from __future__ import annotations

import joblib
import numpy as np
import pytest

from model_export.bundles.novelty import (
    fit_novelty,
    fit_temperature_curve,
    held_out_logits,
    item_splits,
)
from model_export.bundles.wide import Candidate, fit_recipe, make_model
from service.pipeline.classifier import GarmentClassifier
from service.pipeline.novelty import NoveltyTemperature, logits_of, softmax, temperature_of

CLASSES = tuple(f"class{c}" for c in range(5))


def _data(seed: int = 0, per: int = 60, dim: int = 24, shift: float = 0.0) -> tuple:
    """Five classes, one family per call (`shift` moves the family away from the first)."""
    rng = np.random.default_rng(seed)
    means = np.random.default_rng(99).normal(0.0, 1.0, (5, dim))
    away = np.random.default_rng(seed + 7).normal(0.0, 1.0, dim) * shift
    x = np.concatenate([means[c] + away + rng.normal(0.0, 1.2, (per, dim)) for c in range(5)])
    y = np.repeat(np.array(CLASSES), per)
    items = np.array([f"item{seed}-{i // 2}" for i in range(len(y))])
    return x, y, items


def _training() -> tuple:
    parts = [_data(seed, shift=0.3 * seed) for seed in range(3)]
    x, y, items = (np.concatenate([p[k] for p in parts]) for k in range(3))
    family = np.repeat(np.arange(3), len(parts[0][1]))
    return x, y, items, {f"family {f}": family == f for f in range(3)}


def test_the_fitted_curve_recovers_a_known_one():
    rng = np.random.default_rng(1)
    logits = rng.normal(0.0, 3.0, (6000, 5))
    distance = np.exp(rng.normal(0.0, 0.6, 6000))
    t = temperature_of(distance, 0.3, 1.5)
    truth = np.array([rng.choice(5, p=p) for p in softmax(logits / t[:, None])])
    a, b = fit_temperature_curve(logits, distance, truth)
    assert a == pytest.approx(0.3, abs=0.1) and b == pytest.approx(1.5, abs=0.2)


def test_it_keeps_the_answers_and_grows_less_sure_far_from_the_training_features():
    x, y, items, groups = _training()
    c = Candidate((), "logreg", 0.01)
    model = fit_recipe(x, y, groups, c, "novelty", items)
    assert isinstance(model, NoveltyTemperature)
    plain = make_model(c.model, c.C).fit(x, y)
    far, _, _ = _data(5, shift=4.0)
    probe = np.concatenate([x[:50], far[:50]])
    np.testing.assert_array_equal(model.predict(probe), plain.predict(probe))
    np.testing.assert_array_equal(model.predict_proba(probe).argmax(1),
                                  plain.predict_proba(probe).argmax(1))  # fmt: skip
    np.testing.assert_allclose(model.predict_proba(probe).sum(1), 1.0)
    assert model.b > 0.0
    assert np.median(model.distance(far)) > 2.0 * np.median(model.distance(x))
    assert np.median(model.temperature(far)) > np.median(model.temperature(x))


def test_it_is_refused_without_a_logistic_regression_or_items():
    x, y, items, groups = _training()
    with pytest.raises(ValueError, match="novelty"):
        fit_recipe(x, y, groups, Candidate((), "svm", 0.01), "novelty", items)
    with pytest.raises(ValueError, match="novelty"):
        fit_recipe(x, y, groups, Candidate((), "logreg", 0.01), "novelty")
    with pytest.raises(ValueError, match="must not fall"):
        NoveltyTemperature(None, np.zeros(2), np.eye(2), 1.0, 0.0, -0.5)


def test_item_splits_keep_every_item_on_one_side_and_cover_all():
    _, _, items, _ = _training()
    splits = item_splits(items)
    tested = np.concatenate([test for _, test in splits])
    assert sorted(tested) == list(range(len(items)))
    for train, test in splits:
        assert not set(items[train]) & set(items[test])


def test_the_service_loads_it_like_any_calibrated_estimator(tmp_path):
    x, y, items, groups = _training()
    model = fit_novelty(lambda: make_model("logreg", 0.01), x, y, item_splits(items))
    joblib.dump(model, tmp_path / "classifier.joblib")
    loaded = GarmentClassifier.load(tmp_path / "classifier.joblib", CLASSES)
    np.testing.assert_allclose(loaded.probabilities(x[:7]), model.predict_proba(x[:7]))


def test_an_mlp_s_logits_are_those_its_own_softmax_is_taken_of():
    x, y, _, _ = _training()
    mlp = make_model("mlp", 0.0).fit(x, y)
    z = mlp[:-1].transform(x[:40])
    logits = logits_of(mlp[-1], z)
    assert logits.shape == (40, 5)
    np.testing.assert_allclose(softmax(logits), mlp.predict_proba(x[:40]), rtol=1e-10, atol=1e-12)
    logreg = make_model("logreg", 0.01).fit(x, y)
    np.testing.assert_array_equal(
        logits_of(logreg[-1], logreg[:-1].transform(x[:40])), logreg.decision_function(x[:40])
    )
    with pytest.raises(ValueError, match="ReLU MLP"):
        logits_of(object(), z)


def test_an_mlp_takes_the_novelty_temperature_with_its_answers_kept(tmp_path):
    x, y, items, groups = _training()
    c = Candidate((), "mlp", 0.0)
    assert c.name == "encoder mlp"
    model = fit_recipe(x, y, groups, c, "novelty", items)
    assert isinstance(model, NoveltyTemperature)
    plain = make_model("mlp", 0.0).fit(x, y)  # the same seed: the same network
    far, _, _ = _data(5, shift=4.0)
    probe = np.concatenate([x[:50], far[:50]])
    np.testing.assert_array_equal(model.predict(probe), plain.predict(probe))
    assert (plain.classes_[model.predict_proba(probe).argmax(1)] == plain.predict(probe)).all()
    assert np.median(model.temperature(far)) >= np.median(model.temperature(x))
    joblib.dump(model, tmp_path / "classifier.joblib")
    loaded = GarmentClassifier.load(tmp_path / "classifier.joblib", CLASSES)
    np.testing.assert_allclose(loaded.probabilities(x[:7]), model.predict_proba(x[:7]))


def test_the_held_out_fits_give_the_same_numbers_side_by_side_as_one_at_a_time():
    x, y, items, groups = _training()
    splits = item_splits(items)
    make = lambda: make_model("logreg", 0.01)  # noqa: E731
    alone = held_out_logits(make, x, y, splits, workers=1)
    together = held_out_logits(make, x, y, splits, workers=2)
    for a, b in zip(alone, together, strict=True):
        np.testing.assert_array_equal(a, b)
    assert len(alone[0]) == len(y)  # every row held out once by the item folds


def test_the_standardisation_is_the_scaler_s_own_bits_and_keeps_its_checks():
    x, y, items, _ = _training()
    model = fit_novelty(lambda: make_model("logreg", 0.01), x, y, item_splits(items))
    rows = np.random.default_rng(5).normal(0.0, 3.0, (33, x.shape[1])).astype(np.float32)
    for batch in (rows[:1], rows):
        expected = model.model[:-1].transform(batch.astype(np.float64))
        assert np.array_equal(model._standardised(batch), expected)
    # A non-finite feature goes through the scaler's own checks: infinity is refused as before.
    broken = rows[:2].copy()
    broken[0, 3] = np.inf
    with pytest.raises(ValueError, match="infinity"):
        model.predict_proba(broken)
