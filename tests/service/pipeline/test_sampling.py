import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.errors import EmptyPointCloud
from service.pipeline.sampling import sample_cloud


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 3000), st.integers(16, 2048), st.integers(0, 2**32 - 1))
def test_sampling_gives_n_points_with_zero_mean_in_the_unit_ball(m, n, seed):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(m, 3)) * [0.3, 0.2, 0.8] + [1.0, -2.0, 0.5]
    out = sample_cloud(points, n, np.random.default_rng(seed))
    assert out.shape == (n, 3) and out.dtype == np.float32
    assert np.linalg.norm(out, axis=1).max() == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(out.mean(axis=0), 0.0, atol=1e-5)


def test_a_cloud_of_one_repeated_point_has_no_extent_and_is_refused():
    with pytest.raises(EmptyPointCloud, match="no extent"):
        sample_cloud(np.full((5, 3), 0.3), 64, np.random.default_rng(0))


def test_sampling_is_reproducible_from_the_seed():
    points = np.random.default_rng(1).normal(size=(5000, 3))
    a = sample_cloud(points, 1024, np.random.default_rng(7))
    b = sample_cloud(points, 1024, np.random.default_rng(7))
    c = sample_cloud(points, 1024, np.random.default_rng(8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_sampling_without_replacement_when_the_cloud_is_large_enough():
    points = np.random.default_rng(2).normal(size=(1024, 3))
    out = sample_cloud(points, 1024, np.random.default_rng(0))
    assert len(np.unique(out, axis=0)) == 1024


def test_empty_cloud_is_refused():
    with pytest.raises(EmptyPointCloud):
        sample_cloud(np.zeros((0, 3)), 16, np.random.default_rng(0))
