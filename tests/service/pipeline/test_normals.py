"""The compiled normal estimation against open3d's own, bit for bit."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import open3d as o3d
import pytest

from service.pipeline.descriptors import FpfhSettings, descriptor_points
from service.pipeline.flow import Preprocessing, fuse_capture
from service.pipeline.normals import estimate_normals, open3d_normals
from tests.conftest import sphere_capture

SETTINGS = FpfhSettings()
RADIUS, MAX_NN = SETTINGS.normal_radius_m, SETTINGS.max_neighbours


def _down(points: np.ndarray) -> np.ndarray:
    """The descriptor's cloud as `descriptors.oriented_points` downsamples it."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    return np.asarray(cloud.voxel_down_sample(SETTINGS.voxel_size_m).points).copy()


def _drape(n: int, seed: int) -> np.ndarray:
    """A folded, wavy sheet hanging below the gripper, about a garment's size."""
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(-0.25, 0.25, n), rng.uniform(-0.8, 0.0, n)
    return np.stack([u, 0.05 * np.sin(12 * u) + 0.03 * np.cos(7 * v) * (u > 0), v], axis=1)


def _agree(points: np.ndarray, radius: float = RADIUS, max_nn: int = MAX_NN) -> None:
    ours = estimate_normals(points, radius, max_nn)
    assert ours.dtype == np.float64 and ours.shape == points.shape
    np.testing.assert_array_equal(ours, open3d_normals(points, radius, max_nn))


def test_the_normals_of_a_fused_cloud_are_open3ds_bit_for_bit():
    fused = fuse_capture(sphere_capture(n_frames=24), Preprocessing())
    for seed in range(3):
        points = _down(descriptor_points(fused, seed))
        assert len(points) > 500
        _agree(points)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_normals_of_a_draped_sheet_are_open3ds_bit_for_bit(seed):
    _agree(_down(_drape(2048, seed)))
    _agree(_drape(3000, seed), 0.03, 30)  # denser, another search


def test_awkward_clouds_take_open3ds_normals():
    """Rounded coordinates whose distances tie (open3d's tree orders them), a flat sheet and a
    line (degenerate covariances), duplicates, isolated points (fewer than 3 neighbours: the
    identity's normal), a blob, and a cloud with a NaN (handed to open3d whole)."""
    rng = np.random.default_rng(4)
    drape = _drape(4096, 3)
    rounded = np.unique(np.round(drape / 0.005) * 0.005, axis=0)
    flat = np.c_[rng.uniform(-0.3, 0.3, (500, 2)), np.zeros(500)]
    line = np.c_[np.linspace(-0.3, 0.3, 200), np.zeros((200, 2))]
    sheet = _drape(300, 5)
    duplicated = np.concatenate([sheet, sheet[:20], [[5.0, 5.0, 5.0]], [[5.0, 5.0, 5.01]]])
    blob = rng.normal(size=(800, 3)) * 0.1
    for points in (rounded, drape.astype(np.float16).astype(np.float64), flat, line,
                   duplicated, blob, rng.uniform(-1, 1, (40, 3))):  # fmt: skip
        _agree(points)
    nan = blob.copy()
    nan[7] = np.nan
    np.testing.assert_array_equal(estimate_normals(nan, RADIUS, MAX_NN),
                                  open3d_normals(nan, RADIUS, MAX_NN))  # fmt: skip


def test_the_halves_side_by_side_give_the_same_bits():
    points = _down(_drape(2048, 7))
    with ThreadPoolExecutor(2) as pool:
        np.testing.assert_array_equal(estimate_normals(points, RADIUS, MAX_NN, pool.map),
                                      estimate_normals(points, RADIUS, MAX_NN))  # fmt: skip
