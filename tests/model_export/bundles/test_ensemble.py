"""The seed ensemble: its members differ by seed alone, it answers with their mean logits, and the
service loads it (alone or under the novelty temperature) like any classifier; its bagged and
weighted fits, and the mean logits of models of different kinds."""

from __future__ import annotations

import joblib
import numpy as np
import pytest
from sklearn.base import clone
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from model_export.bundles.wide import Candidate, fit_model, fit_recipe, make_model
from model_export.evaluation.ensemble_variants import family_weights
from service.pipeline.classifier import GarmentClassifier
from service.pipeline.ensemble import MeanLogits, SeedEnsemble
from service.pipeline.novelty import NoveltyTemperature, logits_of, softmax

CLASSES = tuple(f"class{c}" for c in range(5))


def _data(seed: int = 0, per: int = 40, dim: int = 16) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    means = np.random.default_rng(99).normal(0.0, 1.0, (5, dim))
    x = np.concatenate([means[c] + rng.normal(0.0, 1.5, (per, dim)) for c in range(5)])
    return x, np.repeat(np.array(CLASSES), per)


def test_members_differ_by_seed_and_the_answer_is_their_mean_logits():
    x, y = _data()
    model = fit_model(make_model("mlp5", 0.0), x, y)
    ensemble = model.steps[-1][1]
    assert isinstance(ensemble, SeedEnsemble) and len(ensemble.estimators_) == 5
    assert [e.random_state for e in ensemble.estimators_] == [0, 1, 2, 3, 4]
    z = model[:-1].transform(x)
    member_logits = [logits_of(e, z) for e in ensemble.estimators_]
    assert not np.allclose(member_logits[0], member_logits[1])  # another start, another fit
    mean = np.mean(member_logits, axis=0)
    np.testing.assert_allclose(model.predict_proba(x), softmax(mean))
    np.testing.assert_array_equal(model.predict(x), ensemble.classes_[mean.argmax(1)])
    # Seed 0's member is the single MLP, fitted alone: the ensemble only adds to it.
    single = fit_model(make_model("mlp", 0.0), x, y)
    np.testing.assert_allclose(member_logits[0], logits_of(single.steps[-1][1], z))


def test_the_service_loads_it_under_the_novelty_temperature(tmp_path):
    x, y = _data()
    items = np.array([f"item-{i // 2}" for i in range(len(y))])
    half = np.arange(len(y)) % 2 == 0
    groups = {"even": half, "odd": ~half}
    model = fit_recipe(x, y, groups, Candidate((), "mlp5", 0.0), "novelty", items)
    assert isinstance(model, NoveltyTemperature)
    joblib.dump(model, tmp_path / "classifier.joblib")
    loaded = GarmentClassifier.load(tmp_path / "classifier.joblib", CLASSES)
    probe, _ = _data(seed=3)
    proba = loaded.probabilities(probe[:20])
    np.testing.assert_allclose(proba.sum(1), 1.0)
    np.testing.assert_array_equal(proba.argmax(1), model.model.predict_proba(probe[:20]).argmax(1))


def test_a_small_fit_holds_out_two_rows_for_every_member():
    x, y = _data(per=2)  # ten rows: a tenth would be one row, which sklearn refuses
    model = fit_model(make_model("mlp5", 0.0), x, y)
    assert all(e.validation_fraction == pytest.approx(0.15)
               for e in model.steps[-1][1].estimators_)  # fmt: skip


def test_it_needs_an_estimator_and_a_seed():
    x, y = _data()
    with pytest.raises(ValueError, match="at least one seed"):
        SeedEnsemble(None).fit(x, y)
    with pytest.raises(ValueError, match="at least one seed"):
        SeedEnsemble(make_model("mlp", 0.0).steps[-1][1], seeds=0).fit(x, y)


def test_bagging_fits_each_member_on_its_own_draw_of_the_rows_and_weights_reach_every_member():
    x, y = _data()
    mlp = make_model("mlp", 0.0).steps[-1][1]
    bagged = SeedEnsemble(mlp, seeds=2, bootstrap=True).fit(x, y)
    for seed, member in enumerate(bagged.estimators_):
        rows = np.random.default_rng(seed).integers(0, len(y), len(y))
        alone = clone(mlp).set_params(random_state=seed).fit(x[rows], y[rows])
        np.testing.assert_array_equal(logits_of(member, x), logits_of(alone, x))
    # Without a bootstrap the members see every row: the plain seed ensemble's members.
    plain = SeedEnsemble(mlp, seeds=2).fit(x, y)
    np.testing.assert_array_equal(
        logits_of(plain.estimators_[1], x),
        logits_of(clone(mlp).set_params(random_state=1).fit(x, y), x),
    )
    # Sample weights reach each member: zero weight on a class's rows changes its fit.
    weights = np.where(y == CLASSES[0], 1e-6, 1.0)
    weighted = SeedEnsemble(mlp, seeds=2).fit(x, y, sample_weight=weights)
    assert not np.allclose(logits_of(weighted.estimators_[0], x),
                           logits_of(plain.estimators_[0], x))  # fmt: skip


def test_mean_logits_weighs_each_model_the_same_and_the_service_loads_it(tmp_path):
    x, y = _data()
    trees = HistGradientBoostingClassifier(max_iter=20, random_state=0)
    model = make_pipeline(StandardScaler(),
                          MeanLogits((SeedEnsemble(make_model("mlp", 0.0).steps[-1][1], 2),
                                      trees))).fit(x, y)  # fmt: skip
    mean = model.steps[-1][1]
    z = model[:-1].transform(x)
    parts = [logits_of(e, z) for e in mean.estimators_]
    assert isinstance(mean.estimators_[0], SeedEnsemble) and len(parts) == 2
    np.testing.assert_allclose(model.decision_function(x), (parts[0] + parts[1]) / 2)
    joblib.dump(model, tmp_path / "classifier.joblib")
    loaded = GarmentClassifier.load(tmp_path / "classifier.joblib", CLASSES)
    expected = softmax(model.decision_function(x[:10]))
    np.testing.assert_allclose(loaded.probabilities(x[:10]), expected)
    with pytest.raises(ValueError, match="at least one estimator"):
        MeanLogits(()).fit(x, y)


def test_family_weights_make_every_family_weigh_the_same():
    families = np.array(["a"] * 30 + ["b"] * 10 + ["c"] * 20)
    w = family_weights(families)
    assert w.mean() == pytest.approx(1.0)
    assert [w[families == f].sum() for f in "abc"] == pytest.approx([20.0, 20.0, 20.0])
