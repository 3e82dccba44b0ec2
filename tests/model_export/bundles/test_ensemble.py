"""The seed ensemble: its members differ by seed alone, it answers with their mean logits, and the
service loads it (alone or under the novelty temperature) like any classifier."""

from __future__ import annotations

import joblib
import numpy as np
import pytest

from model_export.bundles.wide import Candidate, fit_model, fit_recipe, make_model
from service.pipeline.classifier import GarmentClassifier
from service.pipeline.ensemble import SeedEnsemble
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
