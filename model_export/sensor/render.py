"""A virtual consumer RGB-D sensor (ASUS Xtion / Kinect class) watching a wrist turn.

It renders a hanging garment mesh, the gripper holding it, a wall, the floor and a table into
exactly the `Capture` the service accepts, with the depth noise, quantisation and holes of a
structured-light camera (`model_export.sensor.upload` writes it in the wire format of
``POST /v1/classify``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model_export.sensor.frames import FrameCaster
from model_export.sensor.noise import apply_noise
from model_export.sensor.rig import SensorRig, camera_poses, gripper_poses, sample_rig
from model_export.sensor.scene import SceneRaycaster
from service.pipeline.capture import Capture, Intrinsics, validate_capture


def pixel_rays(intrinsics: Intrinsics) -> np.ndarray:
    """(H, W, 3) float32 ray directions through pixel centres, optical camera frame, z = 1."""
    u = (np.arange(intrinsics.width) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(intrinsics.height) - intrinsics.cy) / intrinsics.fy
    rays = np.ones((intrinsics.height, intrinsics.width, 3), dtype=np.float32)
    rays[..., 0] = u[None, :]
    rays[..., 1] = v[:, None]
    return rays


@dataclass(frozen=True)
class RenderedCapture:
    """A rendered capture with the ground truth: labels (N, H, W) uint8, scene.LABEL_* per pixel
    of the surface the ray hit (set also where the sensor reports the pixel missing)."""

    capture: Capture
    labels: np.ndarray


def render_labelled(
    vertices_gripper_m: np.ndarray,
    faces: np.ndarray,
    rig: SensorRig,
    rng: np.random.Generator,
    garment_motion: np.ndarray | None = None,
) -> RenderedCapture:
    """Render a wrist turn and keep which surface every pixel shows; see `render_capture`."""
    return _render(vertices_gripper_m, faces, rig, rng, full_cast=False,
                   garment_motion=garment_motion)  # fmt: skip


def _render(
    vertices_gripper_m: np.ndarray,
    faces: np.ndarray,
    rig: SensorRig,
    rng: np.random.Generator,
    full_cast: bool,
    garment_motion: np.ndarray | None = None,
) -> RenderedCapture:
    """full_cast casts every pixel into every scene every frame: the oracle of the fast path.
    garment_motion: (N, 4, 4) the held garment's pose in the gripper frame at each view (a
    swing about the grasp point), which the capture's reported poses do not know."""
    intrinsics = rig.intrinsics
    T_world_gripper = gripper_poses(rig)
    T_world_camera = camera_poses(rig, rng)
    caster = SceneRaycaster(vertices_gripper_m, faces, rig.scene, rig.T_world_stage)
    frames = FrameCaster(
        caster,
        pixel_rays(intrinsics),
        intrinsics,
        baseline_m=rig.noise.baseline_m,
        projector_shadow=rig.noise.projector_shadow,
        full=full_cast,
    )
    shape = (rig.n_views, rig.height, rig.width)
    depth_m = np.zeros(shape, dtype=np.float32)
    labels = np.zeros(shape, dtype=np.uint8)
    for i in range(rig.n_views):
        T_held = (
            T_world_gripper[i] if garment_motion is None else T_world_gripper[i] @ garment_motion[i]
        )
        z_m, labels[i], cos_incidence, lit = frames.cast(T_world_camera[i], T_held)
        depth_m[i] = apply_noise(z_m, cos_incidence, lit, rig.noise, rng)
    T_c = T_world_camera[0] if rig.mount == "fixed" else T_world_camera
    capture = validate_capture(depth_m, intrinsics, T_c, T_world_gripper)
    return RenderedCapture(capture=capture, labels=labels)


def render_capture(
    vertices_gripper_m: np.ndarray,
    faces: np.ndarray,
    rig: SensorRig,
    rng: np.random.Generator,
    garment_motion: np.ndarray | None = None,
) -> Capture:
    """Render the depth frames a consumer RGB-D camera records while the wrist turns once.

    Parameters
    ----------
    vertices_gripper_m : (V, 3) float32, metres, gripper frame (origin at the grasp point, z up,
        the garment hanging towards -z).
    faces : (F, 3) int32 vertex indices.
    rig : camera, wrist, room and noise.
    rng : the only source of randomness (arm jitter and sensor noise).
    garment_motion : (N, 4, 4) the garment's pose in the gripper frame at each view (a swing),
        unknown to the capture's poses; None: rigidly held.

    Returns
    -------
    Capture with depth_m (n_views, height, width) float32 metres (0 = missing), T_world_camera and
    T_world_gripper (n_views, 4, 4) float64.
    """
    return render_labelled(vertices_gripper_m, faces, rig, rng, garment_motion).capture


def framing_rig(
    vertices_gripper_m: np.ndarray, n_views: int, width: int, height: int, rng: np.random.Generator
) -> SensorRig:
    """Draw a rig that frames this hung mesh (its length and swing radius)."""
    v = vertices_gripper_m
    return sample_rig(
        rng,
        n_views=n_views,
        width=width,
        height=height,
        garment_length_m=float(max(0.2, -v[:, 2].min())),
        garment_radius_m=float(max(0.1, np.sqrt((v[:, :2] ** 2).sum(1)).max())),
    )


def frame_and_render(
    vertices_gripper_m: np.ndarray,
    faces: np.ndarray,
    n_views: int,
    width: int,
    height: int,
    rng: np.random.Generator,
) -> Capture:
    """Draw a rig that frames this hung mesh (`framing_rig`) and render it.

    Parameters
    ----------
    vertices_gripper_m : (V, 3) float32, metres, gripper frame (pin at the origin, z up).
    faces : (F, 3) int32.
    rng : draws the rig, then the arm jitter and the sensor noise.
    """
    rig = framing_rig(vertices_gripper_m, n_views, width, height, rng)
    return render_capture(vertices_gripper_m, faces, rig, rng)
