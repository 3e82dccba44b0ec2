"""The virtual depth sensor against geometric oracles: planes, boxes, shadows, the wire format."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest

from model_export.sensor.noise import SensorNoise, apply_noise
from model_export.sensor.render import _render, pixel_rays, render_capture, render_labelled
from model_export.sensor.rig import SensorRig, gripper_poses, in_view, sample_rig, scaled_intrinsics
from model_export.sensor.scene import LABEL_GARMENT, LABEL_WALL, SceneLayout, SceneRaycaster
from model_export.sensor.upload import read_wire, write_wire

NO_ROOM_CLUTTER = SceneLayout(wall_behind_axis_m=0.6, wall_yaw_rad=0.0, table=False)


def box_below_grasp(size_xyz_m=(0.1, 0.3, 0.5), top_m=-0.04) -> tuple[np.ndarray, np.ndarray]:
    """A box hung below the grasp point, gripper frame, centred on the wrist axis."""
    mesh = o3d.geometry.TriangleMesh.create_box(*size_xyz_m)
    v = np.asarray(mesh.vertices) - [size_xyz_m[0] / 2, size_xyz_m[1] / 2, size_xyz_m[2] - top_m]
    return v.astype(np.float32), np.asarray(mesh.triangles).astype(np.int32)


def level_rig(distance_m: float, noise: SensorNoise, **kwargs) -> SensorRig:
    """A camera level with its aim point, facing the wall squarely: the wall is one depth."""
    kwargs = {"width": 320, "height": 240, **scaled_intrinsics(320, 240), **kwargs}
    return SensorRig(
        distance_m=distance_m,
        gripper_height_m=1.85,
        aim_below_gripper_m=0.45,
        camera_height_m=1.40,
        scene=NO_ROOM_CLUTTER,
        noise=noise,
        **kwargs,
    )


def points_in_gripper_frame(capture, index: int, mask: np.ndarray) -> np.ndarray:
    rays = pixel_rays(capture.intrinsics)
    points_camera = rays[mask] * capture.depth_m[index][mask][:, None]
    T_gripper_camera = np.linalg.inv(capture.T_world_gripper[index]) @ capture.T_world_camera[index]
    return points_camera @ T_gripper_camera[:3, :3].T + T_gripper_camera[:3, 3]


def distance_to_mesh_m(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(faces.astype(np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


@pytest.mark.parametrize("wall_depth_m", [1.2, 2.4])
def test_wall_depth_has_the_mean_and_spread_of_the_noise_model(wall_depth_m):
    noise = SensorNoise()
    rig = level_rig(wall_depth_m - 0.6, noise, n_views=2)
    rendered = render_labelled(*box_below_grasp(), rig, np.random.default_rng(3))
    depth = rendered.capture.depth_m
    on_wall = (rendered.labels == LABEL_WALL) & (depth > 0)
    z = depth[on_wall].astype(np.float64)
    expected_std = np.sqrt(
        noise.axial_sigma_m(wall_depth_m) ** 2 + noise.quantisation_step_m(wall_depth_m) ** 2 / 12
    )
    assert on_wall.sum() > 50_000
    assert abs(z.mean() - wall_depth_m) < 0.002
    assert z.std() == pytest.approx(expected_std, rel=0.15)


def test_noise_free_points_of_every_frame_lie_on_the_mesh_in_the_gripper_frame():
    vertices, faces = box_below_grasp((0.25, 0.4, 0.6))
    rig = replace(
        sample_rig(
            np.random.default_rng(5),
            n_views=12,
            width=320,
            height=240,
            mount="arm",
            noise=SensorNoise.none(),
        ),
        arm_jitter_m=0.02,
    )
    rendered = render_labelled(vertices, faces, rig, np.random.default_rng(6))
    for i in range(rig.n_views):
        mask = rendered.labels[i] == LABEL_GARMENT
        points = points_in_gripper_frame(rendered.capture, i, mask)
        assert len(points) > 1000
        assert distance_to_mesh_m(vertices, faces, points).max() < 0.001


def test_noisy_points_lie_on_the_mesh_within_the_sensor_noise():
    vertices, faces = box_below_grasp((0.25, 0.4, 0.6))
    rig = sample_rig(np.random.default_rng(7), n_views=6, width=320, height=240, mount="arm")
    rendered = render_labelled(vertices, faces, rig, np.random.default_rng(8))
    for i in range(rig.n_views):
        mask = (rendered.labels[i] == LABEL_GARMENT) & (rendered.capture.depth_m[i] > 0)
        points = points_in_gripper_frame(rendered.capture, i, mask)
        error_m = distance_to_mesh_m(vertices, faces, points)
        assert np.median(error_m) < 0.005


def test_gripper_and_wall_are_in_every_frame():
    rig = level_rig(1.4, SensorNoise(), n_views=4)
    capture = render_capture(*box_below_grasp(), rig, np.random.default_rng(9))
    wall_depth_m = rig.distance_m + rig.scene.wall_behind_axis_m
    for i in range(rig.n_views):
        valid = capture.depth_m[i] > 0
        at_wall = np.abs(capture.depth_m[i] - wall_depth_m) < 0.02
        assert at_wall.mean() > 0.3
        points = points_in_gripper_frame(capture, i, valid)
        on_gripper = (np.abs(points[:, :2]).max(axis=1) < 0.06) & (points[:, 2] > 0.04)
        assert on_gripper.sum() > 100


@pytest.mark.parametrize("projector_shadow", [False, True])
def test_cropped_and_cached_cast_equals_the_full_cast_for_a_fixed_camera(projector_shadow):
    noise = replace(SensorNoise.none(), projector_shadow=projector_shadow)
    rig = sample_rig(np.random.default_rng(12), n_views=8, width=320, height=240, noise=noise)
    rig = replace(rig, scene=replace(rig.scene, table=True, table_y_m=0.7))
    mesh = box_below_grasp((0.3, 0.5, 0.9))
    fast = _render(*mesh, rig, np.random.default_rng(0), full_cast=False)
    full = _render(*mesh, rig, np.random.default_rng(0), full_cast=True)
    np.testing.assert_array_equal(fast.capture.depth_m, full.capture.depth_m)
    np.testing.assert_array_equal(fast.labels, full.labels)
    garment = (full.labels == LABEL_GARMENT).mean(axis=(1, 2))
    assert np.all((garment > 0.01) & (garment < 0.5))
    if projector_shadow:
        shaded = (full.capture.depth_m == 0) & (full.labels != LABEL_GARMENT)
        assert shaded.sum() > 100 * rig.n_views


def test_room_may_shadow_only_a_hull_that_a_room_mesh_meets():
    layout = SceneLayout(wall_behind_axis_m=1.0, table=True, table_y_m=0.85, table_x_m=0.2)
    caster = SceneRaycaster(*box_below_grasp(), layout, np.eye(4))
    clear = np.array([[2.0, 0.0, 1.6], [0.0, 0.2, 1.0], [0.0, -0.2, 1.9]])
    assert not caster.room_may_shadow(clear, np.eye(4))
    for crossing in ([-1.2, 0.0, 1.0], [0.0, 0.0, -0.1], [0.2, 0.85, 0.5]):
        assert caster.room_may_shadow(np.vstack([clear, crossing]), np.eye(4))


def test_projector_shadow_on_the_wall_is_as_wide_as_the_baseline_parallax():
    noise = replace(SensorNoise.none(), projector_shadow=True)
    rig = level_rig(
        1.0, noise, n_views=1, width=640, height=480, fx=570.3, fy=570.3, cx=319.5, cy=239.5
    )
    rendered = render_labelled(*box_below_grasp((0.1, 0.3, 0.5)), rig, np.random.default_rng(0))
    rows = rendered.labels[0, :, 320] == LABEL_GARMENT
    rows[: np.flatnonzero(rows)[0] + 20] = False  # skip the rows the gripper shades as well
    missing_per_row = (rendered.capture.depth_m[0][rows] == 0).sum(axis=1)
    z_box_m, z_wall_m = 1.0 - 0.05, 1.6
    expected_px = noise.disparity_focal_px * noise.baseline_m * (1 / z_box_m - 1 / z_wall_m)
    assert np.median(missing_per_row) == pytest.approx(expected_px, abs=1.5)


def test_sampled_rigs_frame_the_turning_garment_and_the_gripper():
    rng = np.random.default_rng(11)
    for length_m in (0.5, 1.1, 1.6):
        for _ in range(20):
            rig = sample_rig(rng, garment_length_m=length_m)
            ring = [(0.3 * np.cos(a), 0.3 * np.sin(a)) for a in np.linspace(0, 2 * np.pi, 12)]
            heights = (rig.gripper_height_m + 0.12, rig.gripper_height_m - length_m)
            assert in_view(rig, np.array([(x, y, z) for z in heights for x, y in ring]))
            assert rig.distance_m + rig.scene.wall_behind_axis_m < rig.noise.max_range_m


def test_wrist_turns_once_in_equal_steps_about_the_vertical():
    rig = SensorRig(n_views=8, wrist_start_rad=0.3)
    T = gripper_poses(rig)
    yaw = np.unwrap(np.arctan2(T[:, 1, 0], T[:, 0, 0]))
    np.testing.assert_allclose(np.diff(yaw), 2 * np.pi / 8, atol=1e-12)
    np.testing.assert_allclose(T[:, :3, 2], np.tile([0.0, 0.0, 1.0], (8, 1)), atol=1e-12)
    np.testing.assert_allclose(T[:, 2, 3], rig.gripper_height_m)


def test_quantised_depth_lies_on_disparity_levels():
    noise = replace(SensorNoise.none(), disparity_subpixel=8)
    z_true = np.linspace(0.6, 4.0, 1000, dtype=np.float32).reshape(20, 50)
    depth = apply_noise(
        z_true, np.ones_like(z_true), np.ones(z_true.shape, bool), noise, np.random.default_rng(0)
    )
    levels = noise.disparity_focal_px * noise.baseline_m * 8 / depth.astype(np.float64)
    np.testing.assert_allclose(levels, np.rint(levels), atol=1e-3)
    assert np.abs(depth - z_true).max() <= noise.quantisation_step_m(4.0) / 2 + 1e-4


def test_grazing_far_and_random_pixels_go_missing():
    noise = replace(
        SensorNoise.none(), max_incidence_deg=78.0, speckle_fraction=0.01, max_range_m=4.5
    )
    z_true = np.full((200, 200), 2.0, dtype=np.float32)
    z_true[:, 190:] = 5.0
    cos = np.ones_like(z_true)
    cos[:100] = np.cos(np.deg2rad(80.0))
    depth = apply_noise(z_true, cos, np.ones(z_true.shape, bool), noise, np.random.default_rng(0))
    assert np.all(depth[:100] == 0) and np.all(depth[:, 190:] == 0)
    assert (depth[100:, :190] == 0).mean() == pytest.approx(0.01, abs=0.004)


def test_pixels_at_depth_jumps_go_missing_in_a_band():
    noise = replace(SensorNoise.none(), edge_band_px=2, edge_dropout_prob=1.0)
    z_true = np.full((50, 60), 1.0, dtype=np.float32)
    z_true[:, 30:] = 2.0
    depth = apply_noise(
        z_true, np.ones_like(z_true), np.ones(z_true.shape, bool), noise, np.random.default_rng(0)
    )
    missing_columns = np.flatnonzero((depth == 0).all(axis=0))
    np.testing.assert_array_equal(missing_columns, [28, 29, 30, 31])
    assert np.all(depth[:, :28] == 1.0) and np.all(depth[:, 32:] == 2.0)


@pytest.mark.parametrize(
    ("fmt", "depth_unit"), [("npz", "mm"), ("npy", "mm"), ("png", "mm"), ("npz", "m")]
)
def test_wire_round_trip_keeps_depth_to_a_millimetre_and_poses_exactly(tmp_path, fmt, depth_unit):
    rig = sample_rig(np.random.default_rng(1), n_views=3, width=160, height=120, mount="arm")
    capture = render_capture(*box_below_grasp(), rig, np.random.default_rng(2))
    back = read_wire(write_wire(capture, tmp_path, fmt=fmt, depth_unit=depth_unit))
    assert np.abs(back.depth_m - capture.depth_m).max() <= 0.0005 + 1e-6
    np.testing.assert_array_equal(back.depth_m > 0, capture.depth_m > 0)
    np.testing.assert_array_equal(back.T_world_camera, capture.T_world_camera)
    np.testing.assert_array_equal(back.T_world_gripper, capture.T_world_gripper)
    assert back.intrinsics == capture.intrinsics


def test_fixed_camera_is_written_as_one_pose(tmp_path):
    import json

    rig = level_rig(1.5, SensorNoise(), n_views=2, width=80, height=60, **scaled_intrinsics(80, 60))
    capture = render_capture(*box_below_grasp(), rig, np.random.default_rng(0))
    meta = json.loads((write_wire(capture, tmp_path) / "meta.json").read_text())
    assert np.array(meta["T_world_camera"]).shape == (4, 4)
    assert np.array(meta["T_world_gripper"]).shape == (2, 4, 4)


def test_same_seed_renders_the_same_capture_and_another_seed_does_not():
    rig = sample_rig(np.random.default_rng(4), n_views=2, width=160, height=120, mount="arm")
    a, b, c = (render_capture(*box_below_grasp(), rig, np.random.default_rng(s)) for s in (1, 1, 2))
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    np.testing.assert_array_equal(a.T_world_camera, b.T_world_camera)
    assert not np.array_equal(a.depth_m, c.depth_m)
