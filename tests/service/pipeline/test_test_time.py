"""Test-time sampling: the encoder's feature averaged over several draws of the cloud."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from service.bundle import load_bundle
from service.pipeline.flow import Preprocessing, encoder_feature, network_input
from service.settings import DEFAULT_BUNDLE
from tests.conftest import REPO


@pytest.fixture(scope="module")
def bundle():
    return load_bundle(DEFAULT_BUNDLE, threads=1)


@pytest.fixture(scope="module")
def float32_encoder():
    """The paper bundle's encoder: float32, so a cloud's feature does not depend on the clouds
    encoded beside it (the default's int8 encoder quantises activations per batch)."""
    return load_bundle(REPO / "bundles" / "paper", threads=1).encoder


def _draws(prep: Preprocessing, turned: bool) -> tuple[np.ndarray, np.ndarray]:
    """The four seeded draws of `_cloud`, the i-th turned by i quarter turns when `turned`."""
    clouds, knns = [], []
    for i in range(4):
        points, knn = network_input(_cloud(), prep, seed=prep.sampling_seed + i)
        if turned:
            a = 2 * np.pi * i / 4
            R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
            points = (points.astype(np.float64) @ R.T).astype(np.float32)
        clouds.append(points)
        knns.append(knn)
    return np.stack(clouds), np.stack(knns)


def _cloud():
    rng = np.random.default_rng(3)
    return (rng.normal(size=(3000, 3)) * [0.2, 0.05, 0.4]).astype(np.float32)


def test_one_draw_is_the_encoders_feature_of_the_network_input(bundle):
    prep = replace(bundle.preprocessing, test_time_samples=1, test_time_turns=False)
    points, knn = network_input(_cloud(), prep)
    expected = bundle.encoder.features(points[None], knn[None])[0]
    assert np.array_equal(encoder_feature(_cloud(), bundle.encoder, prep), expected)


@pytest.mark.parametrize("turned", [False, True])
def test_several_draws_average_the_features_of_each_seeded_draw_turned_in_even_steps(
    bundle, float32_encoder, turned
):
    prep = replace(bundle.preprocessing, test_time_samples=4, test_time_turns=turned)
    got = encoder_feature(_cloud(), float32_encoder, prep)
    points, knn = _draws(prep, turned)
    singles = [float32_encoder.features(points[i : i + 1], knn[i : i + 1])[0] for i in range(4)]
    np.testing.assert_allclose(got, np.mean(singles, 0), rtol=1e-4, atol=1e-5)
    one = encoder_feature(_cloud(), float32_encoder, replace(prep, test_time_samples=1))
    assert not np.allclose(got, one, atol=1e-4)


def test_the_int8_default_encodes_a_captures_draws_as_one_batch(bundle):
    """Its activations are quantised per batch: the feature is the mean over the batch of the
    four draws encoded together (the same bits), close to but not the mean of each alone."""
    prep = bundle.preprocessing
    assert (prep.test_time_samples, prep.test_time_turns) == (4, True)
    got = encoder_feature(_cloud(), bundle.encoder, prep)
    points, knn = _draws(prep, True)
    together = bundle.encoder.features(points, knn).mean(0, dtype=np.float64).astype(np.float32)
    assert np.array_equal(got, together)
    alone = np.mean([bundle.encoder.features(points[i : i + 1], knn[i : i + 1])[0]
                     for i in range(4)], 0)  # fmt: skip
    assert 0 < np.linalg.norm(got - alone) < 0.02 * np.linalg.norm(got)


def test_the_settings_round_trip_through_the_manifest_and_default_to_one_draw():
    prep = Preprocessing(test_time_samples=4, test_time_turns=True)
    assert Preprocessing.from_dict(prep.to_dict()) == prep
    raw = Preprocessing().to_dict()
    del raw["test_time_samples"], raw["test_time_turns"]  # a bundle made before them
    assert Preprocessing.from_dict(raw) == Preprocessing()
    for bad in (0, 17, 2.5, True):
        with pytest.raises(ValueError, match="whole number from 1 to 16"):
            Preprocessing(test_time_samples=bad)  # type: ignore[arg-type]


def test_a_bundle_naming_an_impossible_count_of_draws_is_refused_when_it_loads(tmp_path):
    import json
    import shutil

    from service.errors import BundleError

    folder = tmp_path / "bundle"
    shutil.copytree(DEFAULT_BUNDLE, folder)
    manifest = json.loads((folder / "bundle.json").read_text())
    manifest["preprocessing"]["test_time_samples"] = 0
    (folder / "bundle.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match="test_time_samples"):
        load_bundle(folder, threads=1)
