import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from service.pipeline.neighbours import knn_batch, knn_indices

clouds = st.integers(min_value=8, max_value=64).flatmap(
    lambda n: arrays(np.float32, (n, 3), elements=st.floats(-1, 1, width=32))
)


@settings(max_examples=60, deadline=None)
@given(clouds, st.integers(min_value=1, max_value=8))
def test_knn_distances_match_brute_force(points, k):
    idx = knn_indices(points, k)
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    got = np.take_along_axis(d, idx, axis=1)
    want = np.sort(d, axis=1)[:, :k]
    np.testing.assert_allclose(got, want, atol=1e-5)


@settings(max_examples=60, deadline=None)
@given(clouds)
def test_knn_indices_start_with_the_point_itself(points):
    idx = knn_indices(points, 8)
    assert np.array_equal(idx[:, 0], np.arange(len(points)))
    assert all(len(set(row)) == 8 for row in idx)


def test_knn_puts_the_point_first_even_among_duplicates():
    points = np.zeros((10, 3), dtype=np.float32)
    idx = knn_indices(points, 4)
    assert np.array_equal(idx[:, 0], np.arange(10))


def test_knn_batch_finds_each_clouds_own_nearest_points_by_brute_force():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(3, 50, 3)).astype(np.float32)
    pts[1] *= 10.0  # a cloud of another scale: indices must stay within each cloud
    out = knn_batch(pts, 8)
    assert out.shape == (3, 50, 8) and out.dtype == np.int64
    for cloud, idx in zip(pts, out, strict=True):
        d = np.linalg.norm(cloud[:, None, :] - cloud[None, :, :], axis=2)
        want = np.sort(d, axis=1)[:, :8]
        np.testing.assert_allclose(np.take_along_axis(d, idx, axis=1), want, atol=1e-5)
        assert np.array_equal(idx[:, 0], np.arange(50))


def _reference_agrees(points: np.ndarray, k: int) -> None:
    from service.pipeline.neighbours import knn_reference

    np.testing.assert_array_equal(knn_indices(points, k), knn_reference(points, k))


big_clouds = st.integers(min_value=64, max_value=400).flatmap(
    lambda n: arrays(np.float32, (n, 3), elements=st.floats(-1, 1, width=32))
)


@settings(max_examples=80, deadline=None)
@given(big_clouds, st.integers(min_value=1, max_value=12))
def test_the_grid_search_gives_the_trees_neighbour_lists(points, k):
    """The compiled grid search and scipy's tree (the definition) give the same lists, in the
    same order, on any cloud: hypothesis' clouds hold repeated coordinates and points."""
    _reference_agrees(points, k)


def _lattice(*sides: int) -> np.ndarray:
    return np.stack(np.meshgrid(*[np.arange(float(n)) for n in sides]), -1).reshape(-1, 3)


@pytest.mark.parametrize(
    "make",
    [
        lambda rng: rng.normal(size=(1024, 3)),  # a solid blob
        lambda rng: np.c_[rng.uniform(-1, 1, (1024, 2)), np.zeros(1024)],  # a plane
        lambda rng: np.c_[np.linspace(-1, 1, 1024), np.zeros((1024, 2))],  # a line, even steps
        lambda rng: _lattice(8, 8, 16),  # every distance tied many times
        lambda rng: np.repeat(rng.normal(size=(256, 3)), 4, axis=0),  # each point four times
        lambda rng: np.zeros((100, 3)),  # one point, a hundred times
        lambda rng: np.r_[rng.normal(size=(1000, 3)) * 1e-3, [[50.0, 0, 0]] * 24],  # far apart
        lambda rng: rng.normal(size=(300, 3)) * [1e4, 1e-4, 1.0],  # a needle
    ],
)
def test_the_grid_search_gives_the_trees_lists_on_awkward_clouds(make):
    points = np.asarray(make(np.random.default_rng(3)), dtype=np.float32)
    for k in (1, 8, 9):
        _reference_agrees(points, k)


def test_the_grid_search_gives_the_trees_lists_on_the_encoders_draws(monkeypatch):
    """The service's own input: the sample capture's fused cloud, drawn as the encoder's batch
    is (`flow.encoder_input`), every draw's lists the tree's; and the grid found them, the tree
    asked for (almost) no row."""
    from model_export.sensor.upload import read_wire
    from service.pipeline import neighbours
    from service.pipeline.flow import Preprocessing, fuse_capture
    from service.pipeline.sampling import sample_cloud
    from tests.conftest import SAMPLE_CAPTURE

    cloud = fuse_capture(read_wire(SAMPLE_CAPTURE), Preprocessing())
    draws = [sample_cloud(cloud, 1024, np.random.default_rng(seed)) for seed in range(8)]
    for draw in draws:
        _reference_agrees(draw, 8)
    asked: list[int] = []
    reference = neighbours.knn_reference

    def counted(points, k, rows=None):
        asked.append(len(points) if rows is None else len(rows))
        return reference(points, k, rows)

    monkeypatch.setattr(neighbours, "knn_reference", counted)
    for draw in draws:
        knn_indices(draw, 8)
    assert sum(asked) < 0.01 * 8 * 1024
