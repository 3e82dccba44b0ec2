"""Pose refinement: a hand-eye error of 2 cm and 4 degrees smears the sample's cloud; the fitted
correction brings its shape back, stays of noise size on exact poses (refused there, the cloud
left bit for bit, when a gain check is asked for), and is the same bits on every run."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from model_export.sensor.upload import read_wire
from service.pipeline.flow import Preprocessing, fuse_capture
from service.pipeline.refine import RefineReport, RefineSettings
from tests.conftest import SAMPLE_CAPTURE

PREP = Preprocessing()


def hand_eye_error(cm: float, deg: float, seed: int) -> np.ndarray:
    """(4, 4) camera-frame error of |t| = cm and a rotation of deg about a random axis."""
    rng = np.random.default_rng(seed)
    axis, direction = rng.normal(size=3), rng.normal(size=3)
    E = np.eye(4)
    E[:3, :3] = Rotation.from_rotvec(np.radians(deg) * axis / np.linalg.norm(axis)).as_matrix()
    E[:3, 3] = direction / np.linalg.norm(direction) * cm / 100.0
    return E


def shape_error_m(a: np.ndarray, b: np.ndarray) -> float:
    """Chamfer distance after the best rigid alignment of a onto b (a whole-cloud offset is
    not a smear)."""
    pa = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(a.astype(np.float64)))
    pb = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(b.astype(np.float64)))
    fit = o3d.pipelines.registration.registration_icp(pa, pb, 0.05, np.eye(4))
    moved = np.asarray(pa.transform(fit.transformation).points)
    return 0.5 * float(cKDTree(b).query(moved)[0].mean() + cKDTree(moved).query(b)[0].mean())


@pytest.fixture(scope="module")
def sample():
    capture = read_wire(SAMPLE_CAPTURE)
    return capture, fuse_capture(capture, PREP)


@pytest.mark.slow
def test_a_hand_eye_error_is_corrected(sample):
    capture, clean = sample
    bad = replace(capture, T_world_camera=capture.T_world_camera @ hand_eye_error(2.0, 4.0, 0))
    smeared = fuse_capture(bad, PREP)
    report = RefineReport()
    refined = fuse_capture(bad, PREP, refine=RefineSettings(), refine_report=report)
    assert report.applied, report.reason
    assert report.resegmented  # the region and the planes placed again at the corrected poses
    assert report.residual_after_m < report.residual_before_m
    before, after = shape_error_m(smeared, clean), shape_error_m(refined, clean)
    assert before > 0.01 and after < 0.5 * before, (before, after)
    again = fuse_capture(bad, PREP, refine=RefineSettings())
    assert np.array_equal(again, refined)


def test_exact_poses_get_a_correction_of_noise_size(sample):
    capture, clean = sample
    report = RefineReport()
    kept = fuse_capture(capture, PREP, refine=RefineSettings(min_gain=None), refine_report=report)
    assert report.applied and report.translation_m < 0.01 and report.rotation_deg < 1.0
    assert shape_error_m(kept, clean) < 0.005  # measured 2.7 mm: the fit's own noise
    assert report.to_dict()["views"] == capture.n_frames


def test_the_gain_check_keeps_exact_poses_bit_for_bit(sample):
    capture, clean = sample
    report = RefineReport()
    kept = fuse_capture(capture, PREP, refine=RefineSettings(), refine_report=report)
    assert not report.applied and "closer" in report.reason
    assert report.swing_views == 0 and not report.resegmented
    assert np.array_equal(kept, clean)


def test_too_few_views_are_left_as_they_are(sample):
    capture, _ = sample
    two = replace(capture, depth=capture.depth[:2], T_world_camera=capture.T_world_camera[:2],
                  T_world_gripper=capture.T_world_gripper[:2])  # fmt: skip
    report = RefineReport()
    cloud = fuse_capture(two, PREP, refine=RefineSettings(), refine_report=report)
    assert not report.applied and "at least 3" in report.reason
    assert np.array_equal(cloud, fuse_capture(two, PREP))


def test_pairs_far_apart_in_the_turn_join_once_the_reach_has_narrowed():
    from service.pipeline.refine import _pairs

    s = RefineSettings(pair_offsets=(1, 3, 9), pair_reach_m=(float("inf"), 0.04, 0.025))
    views = [object()] * 36
    wide = _pairs(views, s, 0.06)  # type: ignore[arg-type]
    assert wide == [(a, (a + 1) % 36) for a in range(36)]
    middle = {(b - a) % 36 for a, b in _pairs(views, s, 0.04)}  # type: ignore[arg-type]
    assert middle == {1, 3}
    narrow = {(b - a) % 36 for a, b in _pairs(views, s, 0.025)}  # type: ignore[arg-type]
    assert narrow == {1, 3, 9}
    # An offset that wraps onto the view itself pairs nothing.
    assert _pairs([object()] * 3, s, 0.025) == [(0, 1), (1, 2), (2, 0)]  # type: ignore[arg-type]
    # With a stride, only every stride-th view is a source, at the same offsets; at 2 every
    # view still takes part, the others as targets.
    strided = _pairs(views, s, 0.025, 2)  # type: ignore[arg-type]
    assert {a for a, _ in strided} == set(range(0, 36, 2))
    assert {(b - a) % 36 for a, b in strided} == {1, 3, 9}
    assert {v for pair in strided for v in pair} == set(range(36))


def test_random_thinning_puts_drawn_points_on_their_surface(sample):
    """Sources are among the targets, both on the plane of their drawn neighbours: within
    the sensor's noise of the view's raw points, with unit normals; voxel thinning, the
    other choice, matches sources to sources."""
    from service.pipeline.flow import segment_and_cut
    from service.pipeline.refine import _views

    capture, _ = sample
    crops, _ = segment_and_cut(capture, PREP.region, PREP.support)
    s = RefineSettings()
    views = _views(crops, capture.T_world_camera, s)
    assert len(views) == capture.n_frames
    for v in views:
        assert len(v.p_cam) <= s.max_points_per_view and len(v.q_cam) <= s.max_target_points
        assert cKDTree(v.q_cam).query(v.p_cam)[0].max() == 0.0  # every source is a target
        np.testing.assert_allclose(np.linalg.norm(v.m_cam, axis=1), 1.0, atol=1e-9)
        crop = crops[v.index]
        assert crop is not None
        T_cw = np.linalg.inv(capture.T_world_camera[v.index])
        raw = (crop.points_m.astype(np.float64) + crop.origin_m) @ T_cw[:3, :3].T + T_cw[:3, 3]
        assert np.median(cKDTree(raw).query(v.q_cam)[0]) < 0.004
    voxel = _views(crops, capture.T_world_camera, replace(s, thinning="voxel"))
    assert all(v.q_cam is v.p_cam for v in voxel)
    again = _views(crops, capture.T_world_camera, s)
    assert all(np.array_equal(a.q_cam, b.q_cam) for a, b in zip(views, again, strict=True))


def test_the_pool_gives_the_same_bits_as_one_thread(sample):
    """The views' planes and each target view's matches on two threads (the service's pool):
    the same correction, swing and poses as computed in turn."""
    from concurrent.futures import ThreadPoolExecutor

    from service.pipeline.flow import segment_and_cut
    from service.pipeline.fusion import gravity_frame_poses
    from service.pipeline.refine import refine_poses

    capture, _ = sample
    bad = replace(capture, T_world_camera=capture.T_world_camera @ hand_eye_error(1.0, 2.0, 1))
    crops, _ = segment_and_cut(bad, PREP.region, PREP.support)
    T = gravity_frame_poses(bad.T_world_camera, bad.T_world_gripper)
    one, two = RefineReport(), RefineReport()
    alone = refine_poses(crops, bad.T_world_camera, T, RefineSettings(), one)
    with ThreadPoolExecutor(2) as pool:
        pooled = refine_poses(crops, bad.T_world_camera, T, RefineSettings(), two, pool.map)
    assert one.applied and one.to_dict() == two.to_dict()
    assert np.array_equal(alone, pooled)
