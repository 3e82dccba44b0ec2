import numpy as np
import pytest

from service.errors import EmptyRegion
from service.pipeline.flow import Preprocessing, fuse_capture
from service.pipeline.segment import Region
from tests.conftest import sphere_capture

CENTRE = np.array([0.12, 0.0, -0.4])
RADIUS = 0.15


def test_fusing_a_rendered_sphere_recovers_its_surface_within_3mm_median():
    points = fuse_capture(sphere_capture(n_frames=24), Preprocessing())
    err_mm = np.abs(np.linalg.norm(points - CENTRE, axis=1) - RADIUS) * 1000
    assert points.shape[0] > 2000
    assert np.median(err_mm) < 3.0
    assert np.percentile(err_mm, 95) < 8.0
    # The wrist turns a full circle, so every side of the sphere is seen.
    directions = (points - CENTRE) / np.linalg.norm(points - CENTRE, axis=1, keepdims=True)
    assert directions[:, 0].min() < -0.9 and directions[:, 0].max() > 0.9
    assert directions[:, 1].min() < -0.9 and directions[:, 1].max() > 0.9


def test_segmentation_region_excludes_what_lies_outside_the_cylinder():
    cap = sphere_capture(n_frames=8)
    with pytest.raises(EmptyRegion):
        fuse_capture(cap, Preprocessing(), Region(radius_m=0.3, bottom_m=0.2))
    narrow = fuse_capture(cap, Preprocessing(), Region(radius_m=0.12, bottom_m=1.0))
    assert np.sqrt((narrow[:, :2] ** 2).sum(1)).max() < 0.12 + 0.02


def test_points_inside_the_gripper_ball_are_removed():
    cap = sphere_capture(n_frames=8, centre_gripper_m=(0.0, 0.0, -0.1), radius_m=0.08)
    points = fuse_capture(cap, Preprocessing(), Region(gripper_ball_radius_m=0.12))
    assert np.linalg.norm(points, axis=1).min() > 0.12 - 0.02


def test_a_hash_map_smaller_than_the_surface_grows_to_the_same_cloud():
    from dataclasses import replace

    from service.pipeline.flow import segment_and_cut
    from service.pipeline.fusion import fuse_crops, gravity_frame_poses

    cap = sphere_capture(n_frames=12)
    prep = Preprocessing()
    crops, _ = segment_and_cut(cap, prep.region, prep.support)
    poses = gravity_frame_poses(cap.T_world_camera, cap.T_world_gripper)
    small = fuse_crops(crops, poses, replace(prep.fusion, block_count=16))
    large = fuse_crops(crops, poses, replace(prep.fusion, block_count=8192))
    assert small.shape[0] > 1000
    np.testing.assert_array_equal(small, large)
