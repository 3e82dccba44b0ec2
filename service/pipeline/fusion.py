"""TSDF fusion of segmented depth crops in the gripper frame, as KinectFusion does."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from service.errors import EmptyPointCloud
from service.pipeline.segment import Crop
from service.pipeline.surface import surface_points
from service.pipeline.tsdf import Tsdf, integrate_depth


@dataclass(frozen=True)
class FusionConfig:
    """TSDF parameters: the paper's 2 m / 256 voxels, truncation about 3 voxels."""

    voxel_size_m: float = 2.0 / 256
    sdf_trunc_m: float = 3 * 2.0 / 256
    depth_max_m: float = 6.0
    weight_threshold: float = 1.0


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
    crops: Sequence[Crop | None],
    T_G_camera: np.ndarray,
    config: FusionConfig,
    map_parts: Callable[..., Iterable[Any]] = map,
) -> np.ndarray:
    """Integrate the crops into a TSDF and extract its zero-crossing surface points.

    The surface points are the vertices of the TSDF's marching-cubes mesh: the interpolated
    zero crossings between voxels of opposite sign (`surface_points`; open3d 0.20's point
    extraction returns nothing on CPU, its mesh extraction computes the same crossings).

    Parameters
    ----------
    crops : N segmented crops (None for frames without a valid pixel in the region).
    T_G_camera : (N, 4, 4) float64, camera poses in the gravity-aligned gripper frame.
    config : FusionConfig.
    map_parts : how the integration's and the extraction's halves run (`map` in turn, a thread
        pool's `map` side by side); the same bits either way.

    Returns
    -------
    (M, 3) float32, metres, gravity-aligned gripper frame.
    """
    volume = integrate_crops(crops, T_G_camera, config, map_parts)
    points = surface_points(volume, config.weight_threshold, config.voxel_size_m, map_parts)
    # A canonical order, on which the seeded sampling and so the answer depend: the one every
    # stored cloud has (open3d's extraction, used before, gave its points in a different order
    # on every run).
    return points[np.lexsort((points[:, 2], points[:, 1], points[:, 0]))]


def integrate_crops(
    crops: Sequence[Crop | None],
    T_G_camera: np.ndarray,
    config: FusionConfig,
    map_parts: Callable[..., Iterable[Any]] = map,
) -> Tsdf:
    """The TSDF of the crops (`fuse_crops`' first half), each integrated in turn at its pose
    (`pipeline.tsdf`, open3d's voxel-block TSDF); raises EmptyPointCloud when none touches a
    block."""
    kept = [i for i, crop in enumerate(crops) if crop is not None]
    volume = integrate_depth(
        [crop for crop in crops if crop is not None],
        np.asarray(T_G_camera, dtype=np.float64)[kept],
        voxel_size_m=config.voxel_size_m,
        sdf_trunc_m=config.sdf_trunc_m,
        depth_max_m=config.depth_max_m,
        map_parts=map_parts,
    )
    if volume is None:
        raise EmptyPointCloud("no frame had a valid depth pixel inside the region.")
    return volume
