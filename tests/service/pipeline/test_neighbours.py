import numpy as np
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
