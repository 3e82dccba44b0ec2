"""The negative log-likelihood both temperature fits minimise."""

import numpy as np

from model_export.bundles.scoring import softmax_nll


def test_the_nll_is_that_of_the_softmax_at_a_scalar_or_per_row_temperature():
    rng = np.random.default_rng(0)
    logits, truth = rng.normal(size=(50, 5)) * 3, rng.integers(0, 5, 50)
    t = rng.uniform(0.5, 2.0, 50)
    p = np.exp(logits / t[:, None])
    p /= p.sum(axis=1, keepdims=True)
    assert np.isclose(softmax_nll(logits, truth, t), -np.log(p[np.arange(50), truth]).mean())
    assert np.isclose(softmax_nll(logits, truth, 2.0), softmax_nll(logits, truth, np.full(50, 2.0)))
    # A uniform answer costs log(k); huge logits do not overflow.
    assert np.isclose(softmax_nll(np.zeros((3, 5)), np.zeros(3, int), 1.0), np.log(5))
    assert np.isfinite(softmax_nll(logits * 1e4, truth, 1.0))
