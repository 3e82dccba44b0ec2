"""TSDF fusion of segmented depth crops in the gripper frame, as KinectFusion does."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from service.errors import EmptyPointCloud
from service.segment import Crop


@dataclass(frozen=True)
class FusionConfig:
    """TSDF parameters: the paper's 2 m / 256 voxels, truncation about 3 voxels."""

    voxel_size_m: float = 2.0 / 256
    sdf_trunc_m: float = 3 * 2.0 / 256
    depth_max_m: float = 6.0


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

    Parameters
    ----------
    crops : N segmented crops (None for frames without a valid pixel in the region).
    T_G_camera : (N, 4, 4) float64, camera poses in the gravity-aligned gripper frame.
    config : FusionConfig.

    Returns
    -------
    (M, 3) float32, metres, gravity-aligned gripper frame.
    """
    volume = o3d.pipelines.integration.ScalableTSDFVolume(
        voxel_length=config.voxel_size_m,
        sdf_trunc=config.sdf_trunc_m,
        color_type=o3d.pipelines.integration.TSDFVolumeColorType.NoColor,
    )
    n_integrated = 0
    for crop, T in zip(crops, T_G_camera, strict=True):
        if crop is None:
            continue
        intr = crop.intrinsics
        h, w = crop.depth_m.shape
        depth = o3d.geometry.Image(np.ascontiguousarray(crop.depth_m, dtype=np.float32))
        color = o3d.geometry.Image(np.zeros((h, w, 3), dtype=np.uint8))
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            color,
            depth,
            depth_scale=1.0,
            depth_trunc=config.depth_max_m,
            convert_rgb_to_intensity=False,
        )
        camera = o3d.camera.PinholeCameraIntrinsic(
            width=w, height=h, fx=intr.fx, fy=intr.fy, cx=intr.cx, cy=intr.cy
        )
        volume.integrate(rgbd, camera, np.linalg.inv(T))
        n_integrated += 1
    if n_integrated == 0:
        raise EmptyPointCloud("no frame had a valid depth pixel inside the region.")
    points = np.asarray(volume.extract_point_cloud().points, dtype=np.float32)
    return points
