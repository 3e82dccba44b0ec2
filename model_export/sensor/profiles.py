"""A second rig and sensor profile: cameras of other makes and mounts than the product's own.

The product's captures (`model_export.sensor.rig.sample_rig`) come from a level Kinect-v1-like
camera 1.5-2.2 m away, in a cell kept clear around the garment. This profile draws, per capture
(ranges stated once, here):

- a camera: Kinect v1-like (640x480, fx 570, structured light, noisier than ours),
  Kinect v2-like (512x424, fx 365, time of flight: no disparity steps, no projector shadow,
  flying pixels at edges) or RealSense-like (848x480, fx 425, active stereo, 5 cm baseline);
- a mount: level (0-0.3 m above the aim point) or high (0.3-0.6 m above the gripper, looking down
  at the garment's middle); 0.9-2.5 m from the wrist axis; rolled by up to +-20 degrees;
- framing: in 70 % of captures the camera backs off until the turning garment is in view, in
  the rest it stays where it was drawn, and the garment's bottom may leave the image;
- the room: the gripper 1.0-1.9 m above the floor (below 1.7 m the floor is inside the default
  region), a wall 0.35-1.5 m behind the axis (inside the region below 0.45 m), a table at
  0.5-1.0 m in half of the captures;
- the turn: 8-90 views, 0-15 % of the frames dropped (at least 6 kept).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from model_export.sensor.noise import SensorNoise
from model_export.sensor.rig import FINGER_TOP_M, MAX_FRAMING_DISTANCE_M, SensorRig, in_view
from model_export.sensor.scene import SceneLayout
from service.pipeline.capture import Capture


@dataclass(frozen=True)
class CameraModel:
    """Image size, focal length and depth errors of one make of camera."""

    name: str
    width: int
    height: int
    focal_px: float
    noise: SensorNoise


CAMERAS = (
    CameraModel("kinect_v1_like", 640, 480, 570.3, SensorNoise(
        axial_sigma_base_m=0.0015, axial_sigma_quad_per_m=0.0028, speckle_fraction=0.02)),
    CameraModel("kinect_v2_like", 512, 424, 365.0, SensorNoise(
        axial_sigma_base_m=0.0015, axial_sigma_quad_per_m=0.0006, disparity_subpixel=0,
        disparity_focal_px=365.0, projector_shadow=False, edge_band_px=2,
        edge_dropout_prob=0.95, speckle_fraction=0.005, max_incidence_deg=82.0)),
    CameraModel("realsense_like", 848, 480, 425.0, SensorNoise(
        axial_sigma_base_m=0.001, axial_sigma_quad_per_m=0.004, disparity_focal_px=425.0,
        baseline_m=0.05, disparity_subpixel=16, speckle_fraction=0.03, min_range_m=0.3,
        max_range_m=6.0)),
)  # fmt: skip
DISTANCE_RANGE_M = (0.9, 2.5)
ROLL_RANGE_RAD = (-np.radians(20.0), np.radians(20.0))
GRIPPER_HEIGHT_RANGE_M = (1.0, 1.9)
WALL_RANGE_M = (0.35, 1.5)
VIEWS_RANGE = (8, 90)
DROP_FRACTION_RANGE = (0.0, 0.15)
FIT_PROBABILITY = 0.7


def second_rig(
    rng: np.random.Generator, garment_length_m: float, garment_radius_m: float
) -> tuple[SensorRig, str]:
    """Draw a rig of this profile for a hung garment; returns the rig and the camera's name."""
    camera = CAMERAS[int(rng.integers(len(CAMERAS)))]
    gripper_height = rng.uniform(*GRIPPER_HEIGHT_RANGE_M)
    aim_below = 0.5 * garment_length_m
    if rng.random() < 0.5:
        camera_height = gripper_height - aim_below + rng.uniform(0.0, 0.3)
    else:
        camera_height = gripper_height + rng.uniform(0.3, 0.6)
    side = rng.choice([-1.0, 1.0])
    layout = SceneLayout(
        wall_behind_axis_m=float(rng.uniform(*WALL_RANGE_M)),
        wall_yaw_rad=float(rng.uniform(-0.3, 0.3)),
        table=bool(rng.random() < 0.5),
        table_y_m=float(side * rng.uniform(0.5, 1.0)),
        table_x_m=float(rng.uniform(-0.2, 0.4)),
        table_height_m=float(rng.uniform(0.65, 0.9)),
    )
    rig = SensorRig(
        n_views=int(rng.integers(VIEWS_RANGE[0], VIEWS_RANGE[1] + 1)),
        width=camera.width,
        height=camera.height,
        fx=camera.focal_px,
        fy=camera.focal_px,
        cx=(camera.width - 1) / 2.0,
        cy=(camera.height - 1) / 2.0,
        distance_m=float(rng.uniform(*DISTANCE_RANGE_M)),
        camera_height_m=float(max(camera_height, 0.3)),
        gripper_height_m=float(gripper_height),
        aim_below_gripper_m=float(aim_below),
        roll_rad=float(rng.uniform(*ROLL_RANGE_RAD)),
        wrist_start_rad=float(rng.uniform(0.0, 2.0 * np.pi)),
        camera_azimuth_rad=float(rng.uniform(0.0, 2.0 * np.pi)),
        grip_xy_m=(float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.5, 0.5))),
        scene=layout,
        noise=camera.noise,
    )
    if rng.random() < FIT_PROBABILITY:
        ring = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
        r = garment_radius_m
        heights = (FINGER_TOP_M, -(garment_length_m + 0.05))
        swept = np.array([(r * np.cos(a), r * np.sin(a), gripper_height + z)
                          for z in heights for a in ring])  # fmt: skip
        while not in_view(rig, swept) and rig.distance_m < MAX_FRAMING_DISTANCE_M:
            rig = replace(rig, distance_m=rig.distance_m + 0.05)
    return rig, camera.name


def drop_frames(capture: Capture, rng: np.random.Generator) -> Capture:
    """The capture without a random 0-15 % of its frames (at least 6 kept), order kept."""
    n = len(capture.depth_m)
    n_drop = min(int(round(rng.uniform(*DROP_FRACTION_RANGE) * n)), max(n - 6, 0))
    keep = np.sort(rng.choice(n, n - n_drop, replace=False))
    return Capture(
        depth=capture.depth[keep],
        intrinsics=capture.intrinsics,
        T_world_camera=capture.T_world_camera[keep],
        T_world_gripper=capture.T_world_gripper[keep],
    )
