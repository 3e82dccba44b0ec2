"""TSDF fusion of segmented depth crops in the gripper frame, as KinectFusion does."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import open3d.core as o3c

from service.errors import EmptyPointCloud
from service.pipeline.segment import Crop

BLOCK_RESOLUTION = 8


@dataclass(frozen=True)
class FusionConfig:
    """TSDF parameters: the paper's 2 m / 256 voxels, truncation about 3 voxels."""

    voxel_size_m: float = 2.0 / 256
    sdf_trunc_m: float = 3 * 2.0 / 256
    depth_max_m: float = 6.0
    weight_threshold: float = 1.0
    # The voxel-block hash map's initial capacity (8^3 voxels a block). It grows when a capture
    # touches more, to the same cloud (tested), so this sets only the up-front allocation: a
    # garment touches about 600-1,500 blocks, and 2,048 blocks of two float32 channels (8 MB)
    # stay on the allocator's heap from request to request, where the region's whole volume
    # (8,192 blocks, 33 MB) was mapped and zeroed afresh each time (20-40 ms of a request).
    block_count: int = 2048


def gravity_frame_poses(T_world_camera: np.ndarray, T_world_gripper: np.ndarray) -> np.ndarray:
    """Camera poses in the gravity-aligned gripper frame G of the first frame.

    G has its origin at the gripper and the world's axes (z up). The garment is rigid in the
    gripper frame, so `T_G_camera[i] = R0 @ inv(T_world_gripper[i]) @ T_world_camera[i]`, where
    R0 is the rotation of `T_world_gripper[0]`, keeps it still in G while the wrist turns.

    Parameters
    ----------
    T_world_camera, T_world_gripper : (N, 4, 4) float64.

    Returns
    -------
    (N, 4, 4) float64, T_G_camera.
    """
    R0 = np.eye(4)
    R0[:3, :3] = T_world_gripper[0, :3, :3]
    return np.einsum("ij,njk,nkl->nil", R0, np.linalg.inv(T_world_gripper), T_world_camera)


def fuse_crops(
    crops: Sequence[Crop | None], T_G_camera: np.ndarray, config: FusionConfig
) -> np.ndarray:
    """Integrate the crops into a TSDF and extract its zero-crossing surface points.

    The surface points are the vertices of the TSDF's marching-cubes mesh: the interpolated
    zero crossings between voxels of opposite sign (open3d 0.20's point extraction returns
    nothing on CPU, its mesh extraction computes the same crossings).

    Parameters
    ----------
    crops : N segmented crops (None for frames without a valid pixel in the region).
    T_G_camera : (N, 4, 4) float64, camera poses in the gravity-aligned gripper frame.
    config : FusionConfig.

    Returns
    -------
    (M, 3) float32, metres, gravity-aligned gripper frame.
    """
    device = o3c.Device("CPU:0")
    grid = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight"),
        attr_dtypes=(o3c.float32, o3c.float32),
        attr_channels=(1, 1),
        voxel_size=config.voxel_size_m,
        block_resolution=BLOCK_RESOLUTION,
        block_count=config.block_count,
        device=device,
    )
    trunc_multiplier = config.sdf_trunc_m / config.voxel_size_m
    n_integrated = 0
    for crop, T in zip(crops, T_G_camera, strict=True):
        if crop is None:
            continue
        # Tensors over the arrays' own memory (the crop outlives the call), not copies of them.
        depth = o3d.t.geometry.Image(
            o3c.Tensor.from_numpy(np.ascontiguousarray(crop.depth_m, np.float32))
        )
        K = o3c.Tensor.from_numpy(np.ascontiguousarray(crop.intrinsics.matrix(), np.float64))
        extrinsic = o3c.Tensor.from_numpy(np.ascontiguousarray(np.linalg.inv(T), np.float64))
        frame = {
            "depth": depth,
            "intrinsic": K,
            "extrinsic": extrinsic,
            "depth_scale": 1.0,
            "depth_max": config.depth_max_m,
            "trunc_voxel_multiplier": trunc_multiplier,
        }
        try:
            blocks = grid.compute_unique_block_coordinates(**frame)
        except RuntimeError as exc:
            # open3d aborts on a crop whose few pixels touch no voxel block; such a frame
            # adds nothing to the volume, so it is skipped rather than failing the capture.
            if "No block is touched" not in str(exc):
                raise
            continue
        grid.integrate(block_coords=blocks, **frame)
        n_integrated += 1
    if n_integrated == 0:
        raise EmptyPointCloud("no frame had a valid depth pixel inside the region.")
    try:
        mesh = grid.extract_triangle_mesh(weight_threshold=config.weight_threshold)
    except RuntimeError as exc:
        # open3d 0.20 fails while attaching colours to a surface with no vertex at all (a few
        # pixels integrated, no zero crossing): that is an empty cloud, not a server fault.
        if "has shape {0}" not in str(exc):
            raise
        return np.zeros((0, 3), dtype=np.float32)
    points = mesh.vertex.positions.numpy().astype(np.float32)
    # The voxel hash map is filled by parallel threads, so the extraction order varies from run
    # to run; a canonical order makes the seeded sampling, and so the answer, reproducible.
    return points[np.lexsort((points[:, 2], points[:, 1], points[:, 0]))]
