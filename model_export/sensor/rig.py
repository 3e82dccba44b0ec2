"""The rig of a capture: where the camera stands, how it is mounted, how the wrist turns.

`sample_rig` draws a rig that frames a hung garment; `gripper_poses` and `camera_poses` give the
per-frame poses that `model_export.sensor.render` renders from.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from model_export.sensor.noise import VGA_FOCAL_PX, SensorNoise
from model_export.sensor.scene import SceneLayout
from service.pipeline.capture import Intrinsics

FINGER_TOP_M = 0.12  # height above the grasp point that must stay in view (fingers and palm)
MAX_FRAMING_DISTANCE_M = 4.0


def _rotation_z(theta_rad: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about z by theta_rad."""
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    R = np.zeros(np.shape(theta_rad) + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


@dataclass(frozen=True)
class SensorRig:
    """Camera, wrist and room of one capture. Lengths in metres, angles in radians.

    The stage frame has the wrist axis at x = y = 0, the floor at z = 0 and the camera on +x;
    T_world_stage rotates it by camera_azimuth_rad about z and moves it to grip_xy_m.
    distance_m is the camera's horizontal distance from the wrist axis; the camera looks at the
    point aim_below_gripper_m below the grasp point on the axis. mount "fixed" gives one camera
    pose for every frame; "arm" a pose per frame, jittered by arm_jitter_m and arm_jitter_rad.
    roll_rad turns the camera about its optical axis (a mount that is not level).
    """

    n_views: int = 36
    width: int = 640
    height: int = 480
    fx: float = VGA_FOCAL_PX
    fy: float = VGA_FOCAL_PX
    cx: float = 319.5
    cy: float = 239.5
    distance_m: float = 1.8
    camera_height_m: float = 1.6
    gripper_height_m: float = 1.85
    aim_below_gripper_m: float = 0.55
    mount: str = "fixed"
    arm_jitter_m: float = 0.003
    arm_jitter_rad: float = 0.005
    wrist_start_rad: float = 0.0
    camera_azimuth_rad: float = 0.0
    grip_xy_m: tuple[float, float] = (0.0, 0.0)
    roll_rad: float = 0.0
    # The wrist's angle at each view, instead of n_views equal steps from wrist_start_rad
    # (uneven steps, a turn of less than a circle); its length must be n_views.
    wrist_angles_rad: tuple[float, ...] | None = None
    scene: SceneLayout = field(default_factory=SceneLayout)
    noise: SensorNoise = field(default_factory=SensorNoise)

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics(self.fx, self.fy, self.cx, self.cy, self.width, self.height)

    @property
    def T_world_stage(self) -> np.ndarray:
        """(4, 4) float64 pose of the stage frame in the world."""
        T = np.eye(4)
        T[:3, :3] = _rotation_z(np.array(self.camera_azimuth_rad))
        T[:2, 3] = self.grip_xy_m
        return T


def scaled_intrinsics(width: int, height: int) -> dict[str, float]:
    """fx, fy, cx, cy of the VGA sensor resampled to width x height pixels."""
    return {
        "fx": VGA_FOCAL_PX * width / 640.0,
        "fy": VGA_FOCAL_PX * height / 480.0,
        "cx": (width - 1) / 2.0,
        "cy": (height - 1) / 2.0,
    }


def sample_rig(
    rng: np.random.Generator,
    n_views: int = 36,
    width: int = 640,
    height: int = 480,
    distance_range_m: tuple[float, float] = (1.5, 2.2),
    gripper_height_range_m: tuple[float, float] = (1.7, 2.0),
    camera_above_aim_range_m: tuple[float, float] = (0.1, 0.5),
    wall_behind_range_m: tuple[float, float] = (0.6, 1.5),
    garment_length_m: float = 1.1,
    garment_radius_m: float = 0.3,
    table_probability: float = 0.5,
    mount: str = "fixed",
    noise: SensorNoise | None = None,
) -> SensorRig:
    """Draw a rig whose view holds the gripper and a garment up to garment_length_m long.

    The aim point sits midway between the top of the fingers and the garment's lowest point; the
    drawn distance is raised in 5 cm steps until the vertical cylinder of garment_radius_m that
    the turning garment sweeps, from the fingers to its lowest point, projects into the image.
    """
    intr = scaled_intrinsics(width, height)
    top_m, bottom_m = FINGER_TOP_M, -(garment_length_m + 0.05)
    aim_below = -0.5 * (top_m + bottom_m)
    gripper_height = rng.uniform(*gripper_height_range_m)
    camera_above_aim = rng.uniform(*camera_above_aim_range_m)
    distance = rng.uniform(*distance_range_m)
    side = rng.choice([-1.0, 1.0])
    layout = SceneLayout(
        wall_behind_axis_m=float(rng.uniform(*wall_behind_range_m)),
        wall_yaw_rad=float(rng.uniform(-0.25, 0.25)),
        table=bool(rng.random() < table_probability),
        # The near edge stays >= 0.6 m from the wrist axis, outside the default region: the
        # segmentation assumes a cell kept clear around the hanging garment.
        table_y_m=float(side * rng.uniform(0.9, 1.2)),
        table_x_m=float(rng.uniform(-0.2, 0.4)),
        table_height_m=float(rng.uniform(0.7, 0.8)),
    )
    rig = SensorRig(
        n_views=n_views,
        width=width,
        height=height,
        fx=intr["fx"],
        fy=intr["fy"],
        cx=intr["cx"],
        cy=intr["cy"],
        distance_m=float(distance),
        camera_height_m=float(gripper_height - aim_below + camera_above_aim),
        gripper_height_m=float(gripper_height),
        aim_below_gripper_m=float(aim_below),
        mount=mount,
        wrist_start_rad=float(rng.uniform(0.0, 2.0 * np.pi)),
        camera_azimuth_rad=float(rng.uniform(0.0, 2.0 * np.pi)),
        grip_xy_m=(float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.5, 0.5))),
        scene=layout,
        noise=SensorNoise() if noise is None else noise,
    )
    # The garment swings through a vertical cylinder about the wrist axis while the wrist turns.
    ring = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    cylinder_stage_m = np.array(
        [
            (garment_radius_m * np.cos(a), garment_radius_m * np.sin(a), gripper_height + z)
            for z in (top_m, bottom_m)
            for a in ring
        ]
    )
    while not in_view(rig, cylinder_stage_m) and rig.distance_m < MAX_FRAMING_DISTANCE_M:
        rig = replace(rig, distance_m=rig.distance_m + 0.05)
    return rig


def gripper_poses(rig: SensorRig) -> np.ndarray:
    """(N, 4, 4) float64 T_world_gripper: n_views equal wrist steps over one turn about world z
    (or the rig's own wrist_angles_rad)."""
    theta = rig.wrist_start_rad + 2.0 * np.pi * np.arange(rig.n_views) / rig.n_views
    if rig.wrist_angles_rad is not None:
        if len(rig.wrist_angles_rad) != rig.n_views:
            raise ValueError("wrist_angles_rad must hold n_views angles.")
        theta = np.asarray(rig.wrist_angles_rad, dtype=np.float64)
    T_stage_gripper = np.tile(np.eye(4), (rig.n_views, 1, 1))
    T_stage_gripper[:, :3, :3] = _rotation_z(theta)
    T_stage_gripper[:, 2, 3] = rig.gripper_height_m
    return rig.T_world_stage @ T_stage_gripper


def _look_at(eye_m: np.ndarray, aim_m: np.ndarray) -> np.ndarray:
    """(4, 4) T_frame_camera of a level optical camera at eye_m looking at aim_m."""
    z_axis = (aim_m - eye_m) / np.linalg.norm(aim_m - eye_m)
    x_axis = np.cross(z_axis, [0.0, 0.0, 1.0])
    x_axis /= np.linalg.norm(x_axis)
    T = np.eye(4)
    T[:3, :3] = np.stack([x_axis, np.cross(z_axis, x_axis), z_axis], axis=1)
    T[:3, 3] = eye_m
    return T


def _nominal_T_stage_camera(rig: SensorRig) -> np.ndarray:
    eye = np.array([rig.distance_m, 0.0, rig.camera_height_m])
    T = _look_at(eye, np.array([0.0, 0.0, rig.gripper_height_m - rig.aim_below_gripper_m]))
    if rig.roll_rad:
        T[:3, :3] = T[:3, :3] @ _rotation_z(np.array(rig.roll_rad))
    return T


def in_view(rig: SensorRig, points_stage_m: np.ndarray, margin_px: float = 4.0) -> bool:
    """Whether all (M, 3) stage-frame points project into the nominal camera's image."""
    T_camera_stage = np.linalg.inv(_nominal_T_stage_camera(rig))
    p = points_stage_m @ T_camera_stage[:3, :3].T + T_camera_stage[:3, 3]
    u = rig.fx * p[:, 0] / p[:, 2] + rig.cx
    v = rig.fy * p[:, 1] / p[:, 2] + rig.cy
    return bool(
        np.all(p[:, 2] > 0)
        and np.all((u >= margin_px) & (u <= rig.width - 1 - margin_px))
        and np.all((v >= margin_px) & (v <= rig.height - 1 - margin_px))
    )


def camera_poses(rig: SensorRig, rng: np.random.Generator) -> np.ndarray:
    """(N, 4, 4) float64 T_world_camera, optical frame looking at the aim point, camera level."""
    T_stage_camera = _nominal_T_stage_camera(rig)
    T = np.tile(rig.T_world_stage @ T_stage_camera, (rig.n_views, 1, 1))
    if rig.mount == "arm":
        jitter = Rotation.from_rotvec(rng.normal(0.0, rig.arm_jitter_rad, (rig.n_views, 3)))
        T[:, :3, :3] = jitter.as_matrix() @ T[:, :3, :3]
        T[:, :3, 3] += rng.normal(0.0, rig.arm_jitter_m, (rig.n_views, 3))
    elif rig.mount != "fixed":
        raise ValueError(f"mount must be 'fixed' or 'arm', got {rig.mount!r}.")
    return T
