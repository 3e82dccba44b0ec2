"""Segmentation: keep the depth pixels whose 3-D point hangs below the gripper."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from service.errors import InvalidCapture
from service.pipeline.capture import MM_TO_M, Intrinsics
from service.pipeline.compiled import compiled

MAX_RADIUS_M = 1.0
MAX_BOTTOM_M = 2.5
MAX_TOP_M = 0.5

# The support planes' cut of a frame's points (`support.plane_rows`): the gripper's (3,) float64
# world position -> (P, 6) float32 rows (n_x, n_y, n_z, shift, band, horizontal) of the planes
# about it; a point at (dx, dy, dz) from the gripper has the height
# (n_x * dx + n_y * dy) + (n_z * dz + shift) above a plane and is kept when that is above the
# band (its absolute value, for a horizontal plane that is not the floor).
PlaneCut = Callable[[np.ndarray], np.ndarray]
NO_PLANES = np.zeros((0, 6), dtype=np.float32)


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
    """A segmented depth crop, its kept pixels only, intrinsics moved to the crop.

    values_m : (K,) float32, metres, the depths of the crop pixels kept, rows, cols : (K,) int64;
    points_m : (K, 3) float32, metres, their points with world axes and the origin at
    `origin_m` (the gripper, (3,) float64 world). `depth_m` is the crop as an image.
    """

    values_m: np.ndarray
    intrinsics: Intrinsics
    n_valid: int
    rows: np.ndarray
    cols: np.ndarray
    points_m: np.ndarray
    origin_m: np.ndarray

    @property
    def depth_m(self) -> np.ndarray:
        """(height, width) float32, metres: the kept depths, 0 elsewhere, built on each call.

        A crop holds its kept pixels only (a garment fills a few percent of its box): a
        request's crops held as images took 26.1 MB of the sample's 36 frames, as pixels 8.7."""
        image = np.zeros((self.intrinsics.height, self.intrinsics.width), dtype=np.float32)
        image[self.rows, self.cols] = self.values_m
        return image

    @classmethod
    def of_image(cls, depth_m: np.ndarray, intrinsics: Intrinsics, origin_m: np.ndarray) -> Crop:
        """A crop of a whole depth image's nonzero pixels (NaN among them), without their points
        (fusion needs none)."""
        depth_m = np.asarray(depth_m, dtype=np.float32)
        rows, cols = np.nonzero(depth_m)
        return cls(values_m=depth_m[rows, cols], intrinsics=intrinsics, n_valid=int(rows.size),
                   rows=rows, cols=cols, points_m=np.zeros((0, 3), dtype=np.float32),
                   origin_m=np.asarray(origin_m, dtype=np.float64))  # fmt: skip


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


@compiled
def _region_pixels(
    depth: np.ndarray,
    scale: np.float32,
    box: np.ndarray,
    ray_x: np.ndarray,
    ray_y: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    bounds: np.ndarray,
    planes: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Row by row over the crop `depth[v0:v1, u0:u1]` (box: int64 u0, v0, u1, v1): its pixels
    inside the region and off every plane, in row-major order. All arithmetic is float32, one
    pixel at a time in the order numpy's whole-array expressions take
    (`z * (R[i, 0] * ray_x + (R[i, 1] * ray_y + R[i, 2])) + t[i]`, and `support.off_support`'s
    heights), with no fused multiply-add, so the numpy forms give the same bits (tested).
    Compiled, it releases the GIL.

    depth : (H, W) float32 metres (scale 1), or uint16 millimetres (scale float32 0.001): a
        pixel's metres are float32(depth) * scale, the bits of `capture.depth_mm_to_m`, so the
        frame is converted where the box lies only.
    bounds : float32 (z_near, z_far, radius^2, top, -bottom, gripper ball radius^2).
    planes : (P, 6) float32, `PlaneCut`'s rows.

    Returns the kept pixels' depths (K,) float32 metres, their rows, cols (K,) int64 in the
    crop, points (K, 3) float32 about the gripper, and how many pixels were in the region
    before the cut. (The depths come out as a list rather than written into a crop image and
    gathered again: the gather alone took 0.3 ms a frame, holding the GIL.)
    """
    z_near, z_far, radius2, top, bottom, ball2 = bounds
    u0, v0, u1, v1 = box
    h, w = v1 - v0, u1 - u0
    n_planes = planes.shape[0]
    rows = np.empty(h * w, np.int64)
    cols = np.empty(h * w, np.int64)
    points = np.empty((h * w, 3), np.float32)
    values = np.empty(h * w, np.float32)
    inside = np.empty(w, np.uint8)
    r00, r10, r20 = R[0, 0], R[1, 0], R[2, 0]
    t0, t1, t2 = t[0], t[1], t[2]
    n = 0
    n_region = 0
    for v in range(h):
        row_x = R[0, 1] * ray_y[v] + R[0, 2]
        row_y = R[1, 1] * ray_y[v] + R[1, 2]
        row_z = R[2, 1] * ray_y[v] + R[2, 2]
        line = depth[v0 + v, u0:u1]
        # First the region test of the whole row, without a branch (the compiler vectorises
        # it: most of a row is floor, wall or nothing); then the few pixels inside, in order.
        in_row = 0
        for u in range(w):
            z = np.float32(line[u]) * scale
            dx = z * (r00 * ray_x[u] + row_x) + t0
            dy = z * (r10 * ray_x[u] + row_y) + t1
            dz = z * (r20 * ray_x[u] + row_z) + t2
            radial2 = dx * dx + dy * dy
            ok = ((z >= z_near) & (z <= z_far) & (radial2 <= radius2) & (dz <= top)
                  & (dz >= bottom) & (radial2 + dz * dz > ball2))  # fmt: skip
            inside[u] = ok
            in_row += ok
        if in_row == 0:
            continue
        n_region += in_row
        for u in range(w):
            if not inside[u]:
                continue
            z = np.float32(line[u]) * scale
            dx = z * (r00 * ray_x[u] + row_x) + t0
            dy = z * (r10 * ray_x[u] + row_y) + t1
            dz = z * (r20 * ray_x[u] + row_z) + t2
            off = True
            for j in range(n_planes):
                height = (planes[j, 0] * dx + planes[j, 1] * dy) + (
                    planes[j, 2] * dz + planes[j, 3]
                )
                if planes[j, 5] > 0:
                    height = abs(height)
                if not height > planes[j, 4]:
                    off = False
                    break
            if off:
                rows[n] = v
                cols[n] = u
                points[n, 0] = dx
                points[n, 1] = dy
                points[n, 2] = dz
                values[n] = z
                n += 1
    return values[:n].copy(), rows[:n].copy(), cols[:n].copy(), points[:n].copy(), n_region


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
    cut: PlaneCut | None = None,
) -> tuple[Crop | None, bool]:
    """`segment_frame` with the support planes' cut of the region's points in the same pass,
    before the crop is built: the crop holds the pixels that pass both, the same bits as
    `support.cut_support` of `segment_frame`'s crop afterwards. Also says whether any valid
    pixel fell in the region before the cut (whether `segment_frame` would have kept a crop).

    depth_m may also be the frame's uint16 millimetres as sent (`Capture.depth`): converted
    pixel by pixel inside the region's box only, the same bits as `Capture.frame_m`'s."""
    p_gripper = T_world_gripper[:3, 3]
    box = _pixel_box(_region_corners_world(p_gripper, region), T_world_camera, intrinsics)
    if box is None:
        return None, False
    u0, v0, u1, v1, z_near, z_far = box
    # Relative to the gripper, in float32 (metre-scale offsets lose nothing that matters): a
    # pixel's point is z * (R @ ray) + t, and the ray's rotated components are sums of a
    # per-column and a per-row term. Every point of the region has a camera depth inside its
    # corners' range, so the wall and the floor behind or before it fail the first test.
    f32 = np.float32
    ray_x = (np.arange(u0, u1, dtype=f32) - f32(intrinsics.cx)) / f32(intrinsics.fx)
    ray_y = (np.arange(v0, v1, dtype=f32) - f32(intrinsics.cy)) / f32(intrinsics.fy)
    R = T_world_camera[:3, :3].astype(f32)
    t = (T_world_camera[:3, 3] - p_gripper).astype(f32)
    bounds = np.array([z_near, z_far, region.radius_m**2, region.top_m, -region.bottom_m,
                       region.gripper_ball_radius_m**2], dtype=f32)  # fmt: skip
    planes = NO_PLANES if cut is None else cut(p_gripper.astype(np.float64))
    if depth_m.dtype == np.uint16:  # millimetres, converted in the box only
        frame, scale = np.ascontiguousarray(depth_m), MM_TO_M
    else:
        frame, scale = np.ascontiguousarray(depth_m, dtype=f32), f32(1.0)
    values, rows, cols, points, n_region = _region_pixels(
        frame, scale, np.array([u0, v0, u1, v1], dtype=np.int64), ray_x, ray_y, R, t, bounds,
        planes,
    )  # fmt: skip
    if rows.size == 0:
        return None, n_region > 0
    crop_intr = Intrinsics(
        fx=intrinsics.fx,
        fy=intrinsics.fy,
        cx=intrinsics.cx - u0,
        cy=intrinsics.cy - v0,
        width=u1 - u0,
        height=v1 - v0,
    )
    crop_out = Crop(
        values_m=values,
        intrinsics=crop_intr,
        n_valid=int(rows.size),
        rows=rows,
        cols=cols,
        points_m=points,
        origin_m=p_gripper.astype(np.float64),
    )
    return crop_out, True
