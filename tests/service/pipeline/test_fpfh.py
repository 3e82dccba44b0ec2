"""The compiled FPFH against open3d's own, bit for bit, on fused, rounded and awkward clouds."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import open3d as o3d
import pytest

from service.pipeline.descriptors import FpfhSettings, descriptor_points, fpfh_descriptor
from service.pipeline.flow import Preprocessing, fuse_capture
from service.pipeline.fpfh import fpfh_histograms
from tests.conftest import sphere_capture

SETTINGS = FpfhSettings()
RADIUS = SETTINGS.feature_radius_m
MAX_NN = 2 * SETTINGS.max_neighbours


def _oriented(points: np.ndarray) -> o3d.geometry.PointCloud:
    """The descriptor's cloud: voxel-downsampled, normals estimated as `fpfh_descriptor` does."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    cloud = cloud.voxel_down_sample(SETTINGS.voxel_size_m)
    cloud.estimate_normals(
        o3d.geometry.KDTreeSearchParamHybrid(radius=SETTINGS.normal_radius_m, max_nn=50)
    )
    return cloud


def _open3d(cloud: o3d.geometry.PointCloud, radius: float = RADIUS, max_nn: int = MAX_NN):
    feature = o3d.pipelines.registration.compute_fpfh_feature(
        cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn)
    )
    return np.asarray(feature.data).T


def _ours(cloud: o3d.geometry.PointCloud, radius: float = RADIUS, max_nn: int = MAX_NN, **kw):
    return fpfh_histograms(np.asarray(cloud.points), np.asarray(cloud.normals), radius, max_nn,
                           **kw)  # fmt: skip


def _drape(n: int, seed: int) -> np.ndarray:
    """A folded, wavy sheet hanging below the gripper, about a garment's size."""
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(-0.25, 0.25, n), rng.uniform(-0.8, 0.0, n)
    return np.stack([u, 0.05 * np.sin(12 * u) + 0.03 * np.cos(7 * v) * (u > 0), v], axis=1)


@pytest.fixture(scope="module")
def fused_sphere() -> np.ndarray:
    return fuse_capture(sphere_capture(n_frames=24), Preprocessing())


def test_the_fpfh_of_a_fused_cloud_is_open3ds_bit_for_bit(fused_sphere):
    cloud = _oriented(descriptor_points(fused_sphere))
    assert len(cloud.points) > 500
    assert np.array_equal(_ours(cloud), _open3d(cloud))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_fpfh_of_a_draped_sheet_is_open3ds_bit_for_bit(seed):
    cloud = _oriented(_drape(2048, seed))
    assert np.array_equal(_ours(cloud), _open3d(cloud))


@pytest.mark.parametrize("rounding", ["float16", "5 mm grid"])
def test_rounded_coordinates_whose_distances_tie_take_open3ds_order(rounding):
    # float16 coordinates (as the stored training clouds have) or a grid put neighbours at
    # exactly the same distance: their order, and which is kept at the 100th place, are open3d's.
    drape = _drape(4096, 3)
    if rounding == "float16":
        rounded = drape.astype(np.float16).astype(np.float64)
    else:
        rounded = np.unique(np.round(drape / 0.005) * 0.005, axis=0)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(rounded))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.05, max_nn=50))
    tree = o3d.geometry.KDTreeFlann(cloud)
    ties = 0
    for q in range(len(rounded)):
        _, _, d2 = tree.search_hybrid_vector_3d(rounded[q], RADIUS, MAX_NN)
        ties += int(np.any(np.diff(np.asarray(d2)) == 0))
    assert ties > 10  # the case is exercised
    assert np.array_equal(_ours(cloud), _open3d(cloud))


def test_duplicates_isolated_points_and_small_clouds_match_open3d():
    rng = np.random.default_rng(4)
    sheet = _drape(300, 5)
    points = np.concatenate([sheet, sheet[:20], [[5.0, 5.0, 5.0]], [[5.0, 5.0, 5.05]]])
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.05, max_nn=30))
    # a normal along the line to a neighbour, and one a hair past unit length
    normals = np.asarray(cloud.normals)
    normals[-1] = [0.0, 0.0, 1.0]
    normals[5] *= 1.0 + 2e-16
    cloud.normals = o3d.utility.Vector3dVector(normals)
    ours = _ours(cloud)
    assert np.array_equal(ours, _open3d(cloud))
    lone = _oriented(rng.uniform(-1, 1, (40, 3)))
    assert np.array_equal(_ours(lone, 0.05, 10), _open3d(lone, 0.05, 10))
    assert not _ours(lone, 0.05, 10).any()  # no point has a neighbour within 5 cm
    few = _oriented(sheet[:30])
    assert np.array_equal(_ours(few, RADIUS, 100), _open3d(few, RADIUS, 100))


def test_a_cosine_past_one_by_rounding_orders_as_open3d_does():
    # A normal along the line to its neighbour: n . d / |d| rounds past 1 for many lines, where
    # glibc's acos is NaN; open3d still takes that end as the one with the smaller angle.
    rng = np.random.default_rng(6)
    pairs = 0
    for _ in range(200):
        p1, d = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.05, 0.05, 3)
        norm = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        n2 = d / norm
        if abs((n2[0] * d[0] + n2[1] * d[1] + n2[2] * d[2]) / norm) <= 1.0:
            continue
        n1 = rng.normal(size=3)
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.stack([p1, p1 + d])))
        cloud.normals = o3d.utility.Vector3dVector(np.stack([n1 / np.linalg.norm(n1), n2]))
        assert np.array_equal(_ours(cloud), _open3d(cloud))
        pairs += 1
    assert pairs > 20


def test_the_halves_side_by_side_give_the_same_bits(fused_sphere):
    cloud = _oriented(descriptor_points(fused_sphere))
    with ThreadPoolExecutor(2) as pool:
        assert np.array_equal(_ours(cloud, map_parts=pool.map), _ours(cloud))
        points = descriptor_points(fused_sphere)
        assert np.array_equal(fpfh_descriptor(points, map_parts=pool.map),
                              fpfh_descriptor(points))  # fmt: skip


def test_the_descriptor_is_the_one_open3d_gave(fused_sphere):
    """The pooled descriptor, computed with open3d's FPFH as the service did before."""
    points = descriptor_points(fused_sphere)
    cloud = _oriented(points)
    normals = np.asarray(cloud.normals)
    outward = np.asarray(cloud.points) * np.array([1.0, 1.0, 0.0])
    normals[np.einsum("ij,ij->i", normals, outward) < 0] *= -1.0
    cloud.normals = o3d.utility.Vector3dVector(normals)
    reference = _open3d(cloud)
    expected = np.concatenate([reference.mean(0), reference.std(0)]).astype(np.float32)
    assert np.array_equal(fpfh_descriptor(points), expected)


def test_a_non_finite_or_very_wide_cloud_is_open3ds_own():
    sheet = _oriented(_drape(500, 7))
    points, normals = np.asarray(sheet.points).copy(), np.asarray(sheet.normals).copy()
    wide = points.copy()
    wide[0] = [4e6, -4e6, 4e6]  # the grid would need ~1e23 cells
    for p, n in ((wide, normals), (points, np.where(np.arange(len(points))[:, None] == 3,
                                                      np.nan, normals))):  # fmt: skip
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
        cloud.normals = o3d.utility.Vector3dVector(n)
        assert np.array_equal(fpfh_histograms(p, n, RADIUS, MAX_NN), _open3d(cloud),
                              equal_nan=True)  # fmt: skip
