"""Segmentation: keep the depth pixels whose 3-D point hangs below the gripper."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from service.errors import InvalidCapture
from service.pipeline.capture import Intrinsics

MAX_RADIUS_M = 1.0
MAX_BOTTOM_M = 2.5
MAX_TOP_M = 0.5
# Below this share of the crop in depth range, the in-range pixels are gathered before the
# region test; above it the test runs on the whole crop. Both compute the same numbers.
GATHER_BELOW = 0.5

# A further test of a frame's points: (dx, dy, dz) float32 metres about the gripper, and the
# gripper's (3,) float64 world position -> bool mask of those to keep (the support planes' cut,
# `support.off_support`).
PointTest = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Region:
    """A vertical cylinder under the gripper minus a ball around it; metres, world frame.

    The cylinder's axis is the world vertical through the gripper origin; it reaches
    `top_m` above and `bottom_m` below the gripper.
    """

    radius_m: float = 0.45
    top_m: float = 0.02
    bottom_m: float = 1.7
    gripper_ball_radius_m: float = 0.06

    def __post_init__(self) -> None:
        values = (self.radius_m, self.top_m, self.bottom_m, self.gripper_ball_radius_m)
        if not all(np.isfinite(values)):
            raise InvalidCapture("region values must be finite numbers.")
        if self.radius_m <= 0 or self.bottom_m <= 0:
            raise InvalidCapture("region radius_m and bottom_m must be positive.")
        if self.top_m < -self.bottom_m:
            raise InvalidCapture("region top_m must lie above its bottom.")
        if self.gripper_ball_radius_m < 0:
            raise InvalidCapture("region gripper_ball_radius_m must not be negative.")
        if (
            self.radius_m > MAX_RADIUS_M
            or self.bottom_m > MAX_BOTTOM_M
            or self.top_m > MAX_TOP_M
            or self.gripper_ball_radius_m > MAX_RADIUS_M
        ):
            raise InvalidCapture(
                f"the region may reach at most {MAX_RADIUS_M} m from the axis, {MAX_BOTTOM_M} m "
                f"below and {MAX_TOP_M} m above the gripper: a hanging garment fits, and the "
                "fusion work stays bounded."
            )


@dataclass(frozen=True)
class Crop:
    """A segmented depth crop: pixels outside the region are 0, intrinsics moved to the crop.

    rows, cols : (K,) int64 crop pixels kept; points_m : (K, 3) float32, metres, their points
    with world axes and the origin at `origin_m` (the gripper, (3,) float64 world).
    """

    depth_m: np.ndarray
    intrinsics: Intrinsics
    n_valid: int
    rows: np.ndarray
    cols: np.ndarray
    points_m: np.ndarray
    origin_m: np.ndarray


def _region_corners_world(p_gripper_world: np.ndarray, region: Region) -> np.ndarray:
    r = region.radius_m
    x, y, z = p_gripper_world
    xs = (x - r, x + r)
    ys = (y - r, y + r)
    zs = (z - region.bottom_m, z + region.top_m)
    return np.array([[a, b, c] for a in xs for b in ys for c in zs], dtype=np.float64)


def _pixel_box(
    corners_world: np.ndarray, T_world_camera: np.ndarray, intr: Intrinsics
) -> tuple[int, int, int, int, float, float] | None:
    """Pixel bounding box (u0, v0, u1, v1) of the region and its camera-depth range (m), or
    None when it is out of view."""
    T_camera_world = np.linalg.inv(T_world_camera)
    pc = corners_world @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    z_near, z_far = float(pc[:, 2].min()), float(pc[:, 2].max())
    if z_far <= 0:
        return None
    if z_near <= 1e-3:
        # The region straddles the image plane: its projection is unbounded, use the whole image.
        return 0, 0, intr.width, intr.height, 0.0, z_far
    u = intr.fx * pc[:, 0] / pc[:, 2] + intr.cx
    v = intr.fy * pc[:, 1] / pc[:, 2] + intr.cy
    u0 = max(int(np.floor(u.min())), 0)
    v0 = max(int(np.floor(v.min())), 0)
    u1 = min(int(np.ceil(u.max())) + 1, intr.width)
    v1 = min(int(np.ceil(v.max())) + 1, intr.height)
    if u0 >= u1 or v0 >= v1:
        return None
    return u0, v0, u1, v1, z_near, z_far


def segment_frame(
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    T_world_camera: np.ndarray,
    T_world_gripper: np.ndarray,
    region: Region,
) -> Crop | None:
    """Mask one depth frame to the region hanging below the gripper.

    Only the crop onto which the region's bounding box projects is back-projected.

    Parameters
    ----------
    depth_m : (H, W) float32, metres, 0 invalid.
    intrinsics : Intrinsics of the frame.
    T_world_camera, T_world_gripper : (4, 4) float64 poses of this frame.
    region : Region, world frame about the gripper.

    Returns
    -------
    Crop, or None when no valid pixel falls in the region.
    """
    return segment_frame_tested(depth_m, intrinsics, T_world_camera, T_world_gripper, region)[0]


def segment_frame_tested(
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    T_world_camera: np.ndarray,
    T_world_gripper: np.ndarray,
    region: Region,
    test: PointTest | None = None,
) -> tuple[Crop | None, bool]:
    """`segment_frame` with a further test of the region's points (the support planes' cut)
    in the same call, before the crop is built: the crop holds the pixels that pass both, the
    same bits as applying the test to `segment_frame`'s crop afterwards. Also says whether any
    valid pixel fell in the region before the test (whether `segment_frame` would have kept a
    crop)."""
    p_gripper = T_world_gripper[:3, 3]
    box = _pixel_box(_region_corners_world(p_gripper, region), T_world_camera, intrinsics)
    if box is None:
        return None, False
    u0, v0, u1, v1, z_near, z_far = box
    crop = depth_m[v0:v1, u0:u1]
    # Relative to the gripper, in float32 (metre-scale offsets lose nothing that matters): a
    # pixel's point is z * (R @ ray) + t, and the ray's rotated components are sums of a
    # per-column and a per-row term. Every point of the region has a camera depth inside its
    # corners' range, so the wall and the floor behind or before it fail the first test.
    f32 = np.float32
    ray_x = (np.arange(u0, u1, dtype=f32) - f32(intrinsics.cx)) / f32(intrinsics.fx)
    ray_y = (np.arange(v0, v1, dtype=f32) - f32(intrinsics.cy)) / f32(intrinsics.fy)
    R = T_world_camera[:3, :3].astype(f32)
    t = (T_world_camera[:3, 3] - p_gripper).astype(f32)
    in_range = (crop >= z_near) & (crop <= z_far)
    gathered = np.count_nonzero(in_range) < GATHER_BELOW * in_range.size
    if gathered:
        # Few pixels in depth range (a level camera, the room behind): gather them first.
        vv, uu = np.nonzero(in_range)
        z = crop[vv, uu]
        col_x, row_y = ray_x[uu], ray_y[vv]
    else:
        # Most of the crop in range (a camera looking down at the floor): one pass over it.
        z, col_x, row_y = crop, ray_x[None, :], ray_y[:, None]
    dx, dy, dz = (z * (R[i, 0] * col_x + (R[i, 1] * row_y + R[i, 2])) + t[i] for i in range(3))
    radial2 = dx * dx + dy * dy
    keep = (
        (radial2 <= f32(region.radius_m**2))
        & (dz <= f32(region.top_m))
        & (dz >= f32(-region.bottom_m))
        & ((radial2 + dz * dz) > f32(region.gripper_ball_radius_m**2))
    )
    if gathered:
        rows, cols = vv[keep], uu[keep]
        kept = [dx[keep], dy[keep], dz[keep]]
    else:
        rows, cols = np.nonzero(keep & in_range)
        kept = [dx[rows, cols], dy[rows, cols], dz[rows, cols]]
    in_region = rows.size > 0
    if test is not None and in_region:
        # On the region's points only (elementwise: the same bits as on the whole crop).
        passed = test(kept[0], kept[1], kept[2], p_gripper.astype(np.float64))
        rows, cols, kept = rows[passed], cols[passed], [k[passed] for k in kept]
    if rows.size == 0:
        return None, in_region
    points = np.stack(kept, axis=1)
    masked = np.zeros_like(crop, dtype=np.float32)
    masked[rows, cols] = crop[rows, cols]
    crop_intr = Intrinsics(
        fx=intrinsics.fx,
        fy=intrinsics.fy,
        cx=intrinsics.cx - u0,
        cy=intrinsics.cy - v0,
        width=u1 - u0,
        height=v1 - v0,
    )
    crop_out = Crop(
        depth_m=masked,
        intrinsics=crop_intr,
        n_valid=int(rows.size),
        rows=rows,
        cols=cols,
        points_m=points,
        origin_m=p_gripper.astype(np.float64),
    )
    return crop_out, True
