import numpy as np
import pytest

from service.errors import EmptyRegion
from service.pipeline.flow import Preprocessing, fuse_capture
from service.pipeline.segment import Crop, Region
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


def _open3d_grid(crops, poses, config, block_count: int = 2048):
    """The oracle: open3d's own voxel-block TSDF of the crops (the service's fusion until it
    was compiled), each crop's blocks touched, then integrated."""
    import open3d as o3d
    import open3d.core as o3c

    grid = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight"), attr_dtypes=(o3c.float32, o3c.float32),
        attr_channels=(1, 1), voxel_size=config.voxel_size_m, block_resolution=8,
        block_count=block_count, device=o3c.Device("CPU:0"),
    )  # fmt: skip
    for crop, T in zip(crops, poses, strict=True):
        if crop is None:
            continue
        frame = {"depth": o3d.t.geometry.Image(o3c.Tensor(crop.depth_m.astype(np.float32))),
                 "intrinsic": o3c.Tensor(crop.intrinsics.matrix()),
                 "extrinsic": o3c.Tensor(np.linalg.inv(T)), "depth_scale": 1.0,
                 "depth_max": config.depth_max_m,
                 "trunc_voxel_multiplier": config.sdf_trunc_m / config.voxel_size_m}  # fmt: skip
        try:
            blocks = grid.compute_unique_block_coordinates(**frame)
        except RuntimeError as exc:
            assert "No block is touched" in str(exc)
            continue
        grid.integrate(block_coords=blocks, **frame)
    return grid


def _voxels_of(grid):
    """open3d's grid as the service's Tsdf, its blocks in their lexicographic order."""
    from service.pipeline.tsdf import Tsdf

    hashmap = grid.hashmap()
    active = hashmap.active_buf_indices().numpy()
    keys = hashmap.key_tensor().numpy()[active]
    order = np.lexsort((keys[:, 2], keys[:, 1], keys[:, 0]))
    shape = (-1, 8, 8, 8)
    tsdf = grid.attribute("tsdf").numpy().reshape(shape)[active][order]
    weight = grid.attribute("weight").numpy().reshape(shape)[active][order]
    return Tsdf(blocks=keys[order], tsdf=tsdf, weight=weight)


def _open3d_surface(grid, weight_threshold: float) -> np.ndarray:
    """open3d's own extraction: its marching-cubes mesh's vertices, in the canonical order."""
    try:
        mesh = grid.extract_triangle_mesh(weight_threshold=weight_threshold)
    except RuntimeError as exc:  # open3d 0.20 on a surface without a vertex
        assert "has shape {0}" in str(exc)
        return np.zeros((0, 3), dtype=np.float32)
    return _canonical(mesh.vertex.positions.numpy().astype(np.float32))


def _canonical(points: np.ndarray) -> np.ndarray:
    return points[np.lexsort((points[:, 2], points[:, 1], points[:, 0]))]


def _segmented(source: str):
    from benchmarks.scene_latency import scene_capture
    from model_export.sensor.upload import read_wire
    from service.pipeline.flow import segment_and_cut
    from service.pipeline.fusion import gravity_frame_poses
    from tests.conftest import SAMPLE_CAPTURE

    capture = {"sphere": lambda: sphere_capture(n_frames=12),
               "sample": lambda: read_wire(SAMPLE_CAPTURE),
               "scene": lambda: scene_capture(18)}[source]()  # fmt: skip
    prep = Preprocessing()
    crops, _ = segment_and_cut(capture, prep.region, prep.support)
    return crops, gravity_frame_poses(capture.T_world_camera, capture.T_world_gripper)


@pytest.mark.parametrize("source", ["sphere", "sample", "scene"])
def test_the_compiled_tsdf_holds_open3ds_voxels_bit_for_bit(source):
    """`integrate_crops` against open3d's grid of the same crops, voxel by voxel: the same
    blocks, the same TSDF and weights (float32 bits). On a rendered sphere, the sample capture
    and a scene whose floor, wall and table reach into the region."""
    from service.pipeline.fusion import integrate_crops

    crops, poses = _segmented(source)
    config = Preprocessing().fusion
    ours = integrate_crops(crops, poses, config)
    order = np.lexsort((ours.blocks[:, 2], ours.blocks[:, 1], ours.blocks[:, 0]))
    for block_count in (2048, 16):  # open3d's hash map grown from 16 blocks: the same voxels
        theirs = _voxels_of(_open3d_grid(crops, poses, config, block_count))
        assert ours.blocks.shape[0] > 100
        np.testing.assert_array_equal(ours.blocks[order], theirs.blocks)
        np.testing.assert_array_equal(ours.tsdf[order], theirs.tsdf)
        np.testing.assert_array_equal(ours.weight[order], theirs.weight)
    assert ours.tsdf.dtype == ours.weight.dtype == np.float32


def test_the_compiled_tsdf_matches_open3d_on_awkward_depth():
    """Pixels at and just past depth_max, a hole of NaN pixels (open3d's comparisons pass NaN
    through: such a voxel takes the truncation, +1), a frame that touches no block, poses off
    the turn: open3d's voxels still, bit for bit."""
    from service.pipeline.fusion import integrate_crops

    crops, poses = _segmented("sphere")
    config = Preprocessing().fusion
    rng = np.random.default_rng(7)
    awkward = []
    for i, crop in enumerate(crops):
        depth = crop.depth_m.copy()
        valid = np.flatnonzero(depth > 0)
        r, c = np.unravel_index(valid[len(valid) // 2], depth.shape)
        depth[r - 6 : r + 6, c - 6 : c + 6] = np.nan  # a hole in the middle of the garment
        depth.flat[rng.choice(valid, 20)] = np.float32(config.depth_max_m)
        depth.flat[rng.choice(valid, 20)] = np.nextafter(np.float32(config.depth_max_m), 10)
        depth.flat[rng.choice(valid, 200)] += rng.normal(0, 0.01, 200).astype(np.float32)
        if i == 3:
            depth[:] = 0  # touches nothing: open3d refuses the frame, both skip it
        awkward.append(Crop.of_image(depth, crop.intrinsics, crop.origin_m))
    jitter = poses.copy()
    jitter[:, :3, 3] += rng.normal(0, 0.003, (len(poses), 3))
    ours = integrate_crops(awkward, jitter, config)
    theirs = _voxels_of(_open3d_grid(awkward, jitter, config))
    order = np.lexsort((ours.blocks[:, 2], ours.blocks[:, 1], ours.blocks[:, 0]))
    np.testing.assert_array_equal(ours.blocks[order], theirs.blocks)
    np.testing.assert_array_equal(ours.tsdf[order], theirs.tsdf)
    np.testing.assert_array_equal(ours.weight[order], theirs.weight)


@pytest.mark.parametrize("source", ["sphere", "sample", "scene"])
def test_the_compiled_surface_extraction_gives_open3ds_mesh_vertices_bit_for_bit(source):
    """`surface_points` against open3d's `extract_triangle_mesh` on open3d's own grid: at the
    service's weight threshold and at others (the cubes kept change with it)."""
    from service.pipeline.surface import surface_points

    crops, poses = _segmented(source)
    config = Preprocessing().fusion
    grid = _open3d_grid(crops, poses, config)
    voxels = _voxels_of(grid)
    for threshold in (0.0, config.weight_threshold, 3.0, 1e9):
        reference = _open3d_surface(grid, threshold)
        ours = _canonical(surface_points(voxels, threshold, config.voxel_size_m))
        assert ours.dtype == np.float32
        np.testing.assert_array_equal(ours, reference)
        if threshold <= config.weight_threshold:
            assert reference.shape[0] > 1000


@pytest.mark.parametrize("side_by_side", [False, True])
@pytest.mark.parametrize("source", ["sample", "scene"])
def test_fusion_gives_the_cloud_open3ds_fusion_gave(source, side_by_side):
    """The whole of `fuse_crops` against open3d's integration and extraction of the same crops,
    the points in the same canonical order: every bundle was fitted on such clouds. Its halves
    run in turn (training's fusion) or side by side on the service's threads, the same bits."""
    from service.pipeline.flow import _segment_pool
    from service.pipeline.fusion import fuse_crops

    crops, poses = _segmented(source)
    config = Preprocessing().fusion
    reference = _open3d_surface(_open3d_grid(crops, poses, config), config.weight_threshold)
    parts = _segment_pool().map if side_by_side else map
    np.testing.assert_array_equal(fuse_crops(crops, poses, config, parts), reference)


def test_the_shares_of_the_integration_and_extraction_are_each_others_bits():
    """Every block's voxels are updated by the frames in turn whichever share holds it, and the
    halves' surface points join in block order: the TSDF and the points are the same bits with
    the shares in turn, side by side, or run in the opposite order."""
    from service.pipeline.flow import _segment_pool
    from service.pipeline.fusion import integrate_crops
    from service.pipeline.surface import surface_points

    crops, poses = _segmented("scene")
    config = Preprocessing().fusion

    def backwards(f, items):
        return reversed([f(i) for i in reversed(list(items))])

    volumes = [integrate_crops(crops, poses, config, m) for m in (map, _segment_pool().map,
                                                                   backwards)]  # fmt: skip
    for volume in volumes[1:]:
        np.testing.assert_array_equal(volume.blocks, volumes[0].blocks)
        np.testing.assert_array_equal(volume.tsdf, volumes[0].tsdf)
        np.testing.assert_array_equal(volume.weight, volumes[0].weight)
    points = [surface_points(volumes[0], config.weight_threshold, config.voxel_size_m, m)
              for m in (map, _segment_pool().map, backwards)]  # fmt: skip
    assert points[0].shape[0] > 1000
    for other in points[1:]:
        np.testing.assert_array_equal(other, points[0])


def test_a_grid_whose_surface_has_no_vertex_gives_an_empty_cloud_not_an_error():
    from service.pipeline.fusion import integrate_crops
    from service.pipeline.surface import surface_points

    crops, poses = _segmented("sphere")
    config = Preprocessing().fusion
    volume = integrate_crops(crops[:2], poses[:2], config)
    # Weighted by two views at most: no cube passes a threshold of 2, and open3d itself fails.
    assert _open3d_surface(_open3d_grid(crops[:2], poses[:2], config), 2.0).shape == (0, 3)
    points = surface_points(volume, 2.0, config.voxel_size_m)
    assert points.shape == (0, 3) and points.dtype == np.float32
