"""The truncated signed distance function of the crops, block by block, as open3d builds it.

The same voxels as open3d 0.20's CPU `VoxelBlockGrid` with `compute_unique_block_coordinates`
then `integrate` per frame (tested bit for bit, voxel by voxel). With `surface.surface_points`
the fusion of a 36-view scene took 17.7 ms against open3d's 64.6 (in process, interleaved); the
touch, the integration and the extraction in two shares on the service's two threads, the whole
fusion 27.4 -> 18.7 ms (a slower moment of the machine, 40 interleaved runs):

- touch: every 4th pixel of every 4th row with 0 < depth < depth_max casts a ray from the
  camera centre through its unit-depth point (the camera pose as open3d inverts the extrinsic
  again, in float64, then float32), sampled at 4 evenly spaced depths from max(d - trunc, 0)
  to min(d + trunc, depth_max); the blocks of 8^3 voxels the samples fall in are the frame's;
- integrate: every voxel of each of the frame's blocks is moved into the camera (float32,
  ((x e00 + y e01) + z e02) + e03) and projected (u = (fx x) (1 / z) + cx); inside the image,
  at the pixel (int(u), int(v)) with a depth d in (0, depth_max] and d - z >= -trunc, it takes
  the weighted mean tsdf = (w tsdf + min(d - z, trunc) / trunc) (1 / (w + 1)), w = w + 1.

All of it in float32 in that order, without fused multiply-adds (numba's default): with them
the voxels differ.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from service.pipeline.compiled import compiled_ieee
from service.pipeline.segment import Crop

BLOCK_RESOLUTION = 8  # voxels along a block's side
R = BLOCK_RESOLUTION
RR = R * R
TOUCH_STRIDE = 4  # pixels: open3d touches blocks from every 4th pixel of every 4th row
TOUCH_SAMPLES = 4  # depths along each such pixel's ray
PARTS = 2  # shares of the touch (frames) and of the integration (blocks), for two cores


@dataclass(frozen=True)
class Tsdf:
    """The allocated blocks (in the order first touched) and their voxels.

    blocks : (B, 3) int32, block coordinates (a block spans 8 voxels from 8 * coordinate).
    tsdf, weight : (B, 8, 8, 8) float32, indexed [block, z, y, x]; weight 0 where no frame
        integrated the voxel.
    """

    blocks: np.ndarray
    tsdf: np.ndarray
    weight: np.ndarray


def integrate_depth(
    crops: Sequence[Crop],
    T_G_camera: np.ndarray,
    voxel_size_m: float,
    sdf_trunc_m: float,
    depth_max_m: float,
    map_parts: Callable[..., Iterable[Any]] = map,
) -> Tsdf | None:
    """Integrate the crops' depth in turn at their poses.

    Parameters
    ----------
    crops : N segmented crops (their kept pixels; each is made an image once, to integrate).
    T_G_camera : (N, 4, 4) float64, camera poses in the fusion frame.
    voxel_size_m, sdf_trunc_m, depth_max_m : open3d's voxel size, truncation (voxel_size
        * trunc_voxel_multiplier) and depth_max.
    map_parts : how the `PARTS` shares of the work run: `map` in turn, or a thread pool's `map`
        side by side (the kernels release the GIL). The frames' touches are independent, and a
        voxel is only ever updated by the frames in turn, whichever share holds its block: the
        same bits either way (tested).

    Returns
    -------
    Tsdf, or None when no crop touches a block (open3d refuses such a frame; it is skipped).
    """
    voxel = np.float32(voxel_size_m)
    # (voxel size, truncation, depth_max) as open3d holds them: float32, the truncation the
    # voxel size times the multiplier it is given.
    limits = np.array([voxel, voxel * np.float32(sdf_trunc_m / voxel_size_m), depth_max_m],
                      dtype=np.float32)  # fmt: skip
    # open3d is handed numpy's inverse as the extrinsic: integrate casts it to float32, the
    # touch inverts it once more (float64).
    extrinsics = np.linalg.inv(np.asarray(T_G_camera, dtype=np.float64))

    def touch(frame: int) -> tuple[Crop, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        crop, E = crops[frame], extrinsics[frame]
        K = np.ascontiguousarray(crop.intrinsics.matrix(), dtype=np.float64)
        h, w = crop.intrinsics.height, crop.intrinsics.width
        values = np.ascontiguousarray(crop.values_m, dtype=np.float32)  # the image's dtype
        return crop, values, K, E, _touched_blocks(crop.rows, crop.cols, values, h, w, K, E,
                                                   limits)  # fmt: skip

    frames = list(range(len(crops)))
    shares = [frames[k::PARTS] for k in range(PARTS)]
    done = list(map_parts(lambda share: [touch(i) for i in share], shares))
    every_frame: list[Any] = [None] * len(crops)
    for k, share_done in enumerate(done):
        every_frame[k::PARTS] = share_done
    touched = [frame for frame in every_frame if frame[4].shape[0]]
    if not touched:
        return None
    every = np.concatenate([b for *_, b in touched])
    table, low = block_table(every)
    keys = np.empty_like(every)
    ids, n_blocks = [], 0
    for *_, blocks in touched:
        frame_ids, n_blocks = _block_ids(blocks, table, low, keys, n_blocks)
        ids.append(frame_ids)
    tsdf = np.zeros((n_blocks, R, R, R), dtype=np.float32)
    weight = np.zeros((n_blocks, R, R, R), dtype=np.float32)
    pixels = max(c.intrinsics.height * c.intrinsics.width for c, *_ in touched)

    def integrate(part: int) -> None:
        # The share's blocks (every PARTS-th), every frame in turn. One image buffer a share
        # for every frame's crop image (`Crop.depth_m`'s pixels), cleared after each: a fresh
        # zeroed image a frame and numpy's scatter into it took 2.6 of the 21 ms of a 36-view
        # scene's integration.
        image = np.zeros(pixels, dtype=np.float32)
        for (crop, values, K, E, _), frame_ids in zip(touched, ids, strict=True):
            h, w = crop.intrinsics.height, crop.intrinsics.width
            _integrate_frame(frame_ids, keys, tsdf, weight, crop.rows, crop.cols, values, h, w,
                             image, K, E, limits, part, PARTS)  # fmt: skip

    list(map_parts(integrate, range(PARTS)))
    return Tsdf(blocks=keys[:n_blocks].copy(), tsdf=tsdf, weight=weight)


@compiled_ieee
def _camera_pose(E: np.ndarray) -> np.ndarray:
    """open3d's inverse of a rigid extrinsic (float64): R^T, and -(R^T t) summed in order."""
    P = np.zeros((4, 4), dtype=np.float64)
    for i in range(3):
        for j in range(3):
            P[i, j] = E[j, i]
    for i in range(3):
        P[i, 3] = -((P[i, 0] * E[0, 3] + P[i, 1] * E[1, 3]) + P[i, 2] * E[2, 3])
    P[3, 3] = 1.0
    return P


@compiled_ieee
def _touched_blocks(rows: np.ndarray, cols: np.ndarray, values: np.ndarray, h: int, w: int,
                    K: np.ndarray, E: np.ndarray, limits: np.ndarray) -> np.ndarray:  # fmt: skip
    """(T, 3) int32: the blocks that the touching pixels among a (h, w) crop's kept ones
    (rows, cols, depths values) touch, each once, in the order first touched. The touching
    pixels are every 4th of every 4th row, x < 4 (w // 4) and y < 4 (h // 4); the others of
    the crop image hold 0, which touches nothing."""
    f32 = np.float32
    voxel, trunc, depth_max = limits[0], limits[1], limits[2]
    P = _camera_pose(E)
    p = np.empty((3, 4), dtype=np.float32)
    for i in range(3):
        for j in range(4):
            p[i, j] = f32(P[i, j])
    fx, fy, cx, cy = f32(K[0, 0]), f32(K[1, 1]), f32(K[0, 2]), f32(K[1, 2])
    block_size = voxel * f32(R)
    zero, one, steps = f32(0.0), f32(1.0), f32(TOUCH_SAMPLES - 1)
    row_end = TOUCH_STRIDE * (h // TOUCH_STRIDE)
    col_end = TOUCH_STRIDE * (w // TOUCH_STRIDE)
    touching = np.zeros(values.shape[0], dtype=np.bool_)
    for k in range(values.shape[0]):
        y, x = rows[k], cols[k]
        touching[k] = (
            y % TOUCH_STRIDE == 0 and x % TOUCH_STRIDE == 0 and y < row_end and x < col_end
        )
    samples = np.empty((int(touching.sum()) * TOUCH_SAMPLES, 3), np.int32)
    n = 0
    for k in range(values.shape[0]):
        if not touching[k]:
            continue
        y, x = rows[k], cols[k]
        d = values[k]
        if not (d > zero and d < depth_max):
            continue
        # The ray through the pixel's point at unit depth, in the fusion frame.
        xc = ((f32(x) - cx) * one) / fx
        yc = ((f32(y) - cy) * one) / fy
        dx = (((xc * p[0, 0] + yc * p[0, 1]) + one * p[0, 2]) + p[0, 3]) - p[0, 3]
        dy = (((xc * p[1, 0] + yc * p[1, 1]) + one * p[1, 2]) + p[1, 3]) - p[1, 3]
        dz = (((xc * p[2, 0] + yc * p[2, 1]) + one * p[2, 2]) + p[2, 3]) - p[2, 3]
        nearest, farthest = d - trunc, d + trunc
        t_min = zero if nearest < zero else nearest
        t_max = depth_max if depth_max < farthest else farthest
        t_step = (t_max - t_min) / steps
        t = t_min
        for _ in range(TOUCH_SAMPLES):
            samples[n, 0] = np.int32(np.floor((p[0, 3] + t * dx) / block_size))
            samples[n, 1] = np.int32(np.floor((p[1, 3] + t * dy) / block_size))
            samples[n, 2] = np.int32(np.floor((p[2, 3] + t * dz) / block_size))
            n += 1
            t += t_step
    if n == 0:
        return samples[:0].copy()
    table, low = block_table(samples[:n])
    unique = np.empty((n, 3), dtype=np.int32)
    m = 0
    for k in range(n):
        a, b, c = samples[k, 0] - low[0], samples[k, 1] - low[1], samples[k, 2] - low[2]
        if table[a, b, c] < 0:
            table[a, b, c] = m
            unique[m] = samples[k]
            m += 1
    return unique[:m].copy()


@compiled_ieee
def block_table(blocks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A dense table over the blocks' bounding box, one block wider on every side, all -1,
    and the box's lowest corner: the block lookup of the touch, the integration and
    `surface.surface_points`."""
    low = blocks[0].astype(np.int64)
    high = blocks[0].astype(np.int64)
    for j in range(blocks.shape[0]):
        for d in range(3):
            low[d] = min(low[d], blocks[j, d])
            high[d] = max(high[d], blocks[j, d])
    low -= 1
    size = high - low + 2
    return np.full((size[0], size[1], size[2]), -1, dtype=np.int32), low


@compiled_ieee
def _block_ids(
    blocks: np.ndarray,
    table: np.ndarray,
    low: np.ndarray,
    keys: np.ndarray,
    n_blocks: int,
) -> tuple[np.ndarray, int]:
    """The rows of the frame's (distinct) blocks in `keys`, allocating the new ones."""
    ids = np.empty(blocks.shape[0], dtype=np.int32)
    for k in range(blocks.shape[0]):
        a, b, c = blocks[k, 0] - low[0], blocks[k, 1] - low[1], blocks[k, 2] - low[2]
        if table[a, b, c] < 0:
            table[a, b, c] = n_blocks
            keys[n_blocks] = blocks[k]
            n_blocks += 1
        ids[k] = table[a, b, c]
    return ids, n_blocks


@compiled_ieee
def _integrate_frame(
    ids: np.ndarray,
    keys: np.ndarray,
    tsdf: np.ndarray,
    weight: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    values: np.ndarray,
    H: int,
    W: int,
    image: np.ndarray,
    K: np.ndarray,
    E: np.ndarray,
    limits: np.ndarray,
    part: int,
    parts: int,
) -> None:
    """Every voxel of the frame's blocks `ids` in share `part` of `parts` (the blocks whose row
    is part modulo parts), updated in place, from the (H, W) crop image of the kept pixels
    (rows, cols, depths values; 0 elsewhere), written into the zeroed buffer `image` and
    cleared again after.

    Per z layer of a block, three loops over its 64 voxels, so that the compiler vectorises the
    arithmetic (loops of 8 it does not): project and test the image bounds; read the depth; test
    it and update. The float32 operations are open3d's, in its order."""
    f32 = np.float32
    voxel, trunc, depth_max = limits[0], limits[1], limits[2]
    e = np.empty((3, 4), dtype=np.float32)
    for i in range(3):
        for j in range(4):
            e[i, j] = f32(E[i, j])
    fx, fy, cx, cy = f32(K[0, 0]), f32(K[1, 1]), f32(K[0, 2]), f32(K[1, 2])
    width = np.int32(W)
    last_row, last_col = f32(H) - f32(1.0), f32(W) - f32(1.0)
    pixels = image[: H * W]
    for k in range(values.shape[0]):
        pixels[rows[k] * W + cols[k]] = values[k]
    tsdf_flat = tsdf.reshape(tsdf.size)
    weight_flat = weight.reshape(weight.size)
    axis = np.empty((3, 3, R), dtype=np.float32)  # [camera row, voxel axis, index]
    scratch = np.empty((6, RR), dtype=np.float32)
    at = np.empty(RR, dtype=np.int32)
    for k in range(ids.shape[0]):
        if ids[k] % parts != part:
            continue
        _integrate_block(ids[k], keys, tsdf_flat, weight_flat, pixels, width, e, fx, fy, cx,
                         cy, voxel, trunc, depth_max, last_row, last_col, axis, scratch,
                         at)  # fmt: skip
    for k in range(values.shape[0]):
        pixels[rows[k] * W + cols[k]] = 0.0


@compiled_ieee
def _integrate_block(
    b: int,
    keys: np.ndarray,
    tsdf_flat: np.ndarray,
    weight_flat: np.ndarray,
    pixels: np.ndarray,
    width: np.int32,
    e: np.ndarray,
    fx: np.float32,
    fy: np.float32,
    cx: np.float32,
    cy: np.float32,
    voxel: np.float32,
    trunc: np.float32,
    depth_max: np.float32,
    last_row: np.float32,
    last_col: np.float32,
    axis: np.ndarray,
    scratch: np.ndarray,
    at: np.ndarray,
) -> None:
    """`_integrate_frame`'s work on one block, in the scratch arrays given."""
    f32 = np.float32
    zero, one, below = f32(0.0), f32(1.0), -trunc
    s0, s1, s2, z_cam, seen = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    # Locals, not array reads, in the loops: stores there could alias the array.
    e03, e13, e23 = e[0, 3], e[1, 3], e[2, 3]
    for k in range(R):
        for a in range(3):
            coordinate = f32(keys[b, a] * R + k) * voxel
            for r in range(3):
                axis[r, a, k] = coordinate * e[r, a]
    for yv in range(R):
        for xv in range(R):
            s0[yv * R + xv] = axis[0, 0, xv] + axis[0, 1, yv]
            s1[yv * R + xv] = axis[1, 0, xv] + axis[1, 1, yv]
            s2[yv * R + xv] = axis[2, 0, xv] + axis[2, 1, yv]
    for zv in range(R):
        q0, q1, q2 = axis[0, 2, zv], axis[1, 2, zv], axis[2, 2, zv]
        for j in range(RR):
            zc = (s2[j] + q2) + e23
            xc = (s0[j] + q0) + e03
            yc = (s1[j] + q1) + e13
            inv_z = one / zc
            u = (fx * xc) * inv_z + cx
            v = (fy * yc) * inv_z + cy
            inside = (zc > zero) & (v >= zero) & (u >= zero) & (v <= last_row) & (u <= last_col)
            z_cam[j] = zc
            column = np.int32(u if inside else zero)
            row = np.int32(v if inside else zero)
            at[j] = (row * width + column) if inside else np.int32(-1)
        for j in range(RR):
            seen[j] = pixels[at[j]] if at[j] >= 0 else zero
        base = (b * R + zv) * RR
        for j in range(RR):
            d = seen[j]
            sdf = d - z_cam[j]
            keep = (~(d <= zero)) & (~(d > depth_max)) & (~(sdf < below))
            sdf = (sdf if sdf < trunc else trunc) / trunc
            w = weight_flat[base + j]
            t = tsdf_flat[base + j]
            mean = (w * t + sdf) * (one / (w + one))
            tsdf_flat[base + j] = mean if keep else t
            weight_flat[base + j] = (w + one) if keep else w
