"""A fused TSDF's surface points: its zero crossings, where open3d's marching cubes puts them."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from service.pipeline.compiled import compiled_ieee
from service.pipeline.tsdf import BLOCK_RESOLUTION, Tsdf, block_table

R = BLOCK_RESOLUTION


def surface_points(
    volume: Tsdf,
    weight_threshold: float,
    voxel_size_m: float,
    map_parts: Callable[..., Iterable[Any]] = map,
) -> np.ndarray:
    """The TSDF's zero crossings: the vertices open3d 0.20's `extract_triangle_mesh` gives for
    the same voxels (CPU), the same float32 bits, in block order, without the triangles.

    open3d's marching cubes keeps a cube of 2x2x2 voxels when every corner lies in an allocated
    block with a weight above the threshold, and puts one vertex on each edge of a kept cube
    whose ends differ in the sign of the TSDF, owned by the edge's lower end (each voxel owns
    its +x, +y and +z edges, however many kept cubes share them), at
    `voxel_size * (index + (0 - t) / (t_next - t))` along the edge (float32). This computes that
    rule in compiled passes over the blocks, 7-14x faster than open3d's extraction, which also
    builds the triangles and their normals (tested against it, bit for bit).

    map_parts : how the two halves of the blocks run in each pass: `map` in turn, or a thread
        pool's `map` side by side (the passes release the GIL; each block's cubes and vertices
        are its own, the halves' vertices joined in block order: the same bits either way).

    Returns
    -------
    (M, 3) float32, metres, the TSDF's frame.
    """
    n = volume.blocks.shape[0]
    if n == 0:
        return np.zeros((0, 3), dtype=np.float32)
    keys = np.ascontiguousarray(volume.blocks, dtype=np.int32)
    table, low = _block_lookup(keys)
    kept = np.zeros((n, R, R, R), dtype=np.bool_)
    halves = [(0, n // 2), (n // 2, n)]
    threshold = np.float32(weight_threshold)
    list(map_parts(lambda h: _kept_cubes(keys, volume.weight, threshold, table, low, kept, *h),
                   halves))  # fmt: skip
    voxel = np.float32(voxel_size_m)
    found = list(map_parts(lambda h: _zero_crossings(keys, volume.tsdf, table, low, kept, voxel,
                                                     *h), halves))  # fmt: skip
    return np.concatenate(found)


@compiled_ieee
def _block_lookup(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`tsdf.block_table` of the blocks keys (B, 3) int32, each block's cell holding its row."""
    table, low = block_table(keys)
    for j in range(keys.shape[0]):
        table[keys[j, 0] - low[0], keys[j, 1] - low[1], keys[j, 2] - low[2]] = j
    return table, low


@compiled_ieee
def _kept_cubes(
    keys: np.ndarray,
    weight: np.ndarray,
    weight_threshold: np.float32,
    table: np.ndarray,
    low: np.ndarray,
    kept: np.ndarray,
    start: int,
    stop: int,
) -> None:
    """Blocks start..stop of `surface_points`' first pass: the kept cubes, by their lowest
    corner, every corner weighted above the threshold, so in an allocated block (the block
    and its +1 neighbours hold the corners). keys (B, 3) int32 block coordinates, weight
    (B, R, R, R) float32 [block, z, y, x]; kept (B, R, R, R) bool, written."""
    heavy = np.zeros((R + 1, R + 1, R + 1), dtype=np.bool_)
    for j in range(start, stop):
        bx, by, bz = keys[j, 0] - low[0], keys[j, 1] - low[1], keys[j, 2] - low[2]
        for oz in range(2):
            for oy in range(2):
                for ox in range(2):
                    other = table[bx + ox, by + oy, bz + oz]
                    z0, y0, x0 = oz * R, oy * R, ox * R
                    for z in range(z0, R + oz):
                        for y in range(y0, R + oy):
                            for x in range(x0, R + ox):
                                heavy[z, y, x] = other >= 0 and (
                                    weight[other, z - z0, y - y0, x - x0] > weight_threshold
                                )
        for z in range(R):
            for y in range(R):
                for x in range(R):
                    kept[j, z, y, x] = (
                        heavy[z, y, x] and heavy[z, y, x + 1] and heavy[z, y + 1, x]
                        and heavy[z, y + 1, x + 1] and heavy[z + 1, y, x]
                        and heavy[z + 1, y, x + 1] and heavy[z + 1, y + 1, x]
                        and heavy[z + 1, y + 1, x + 1]
                    )  # fmt: skip


@compiled_ieee
def _zero_crossings(
    keys: np.ndarray,
    tsdf: np.ndarray,
    table: np.ndarray,
    low: np.ndarray,
    kept: np.ndarray,
    voxel_size: np.float32,
    start: int,
    stop: int,
) -> np.ndarray:
    """Blocks start..stop of `surface_points`' second pass, given every block's kept cubes:
    their vertices, (M, 3) float32 in metres, in block order. tsdf (B, R, R, R) float32
    [block, z, y, x]."""
    # 2. The edges each voxel owns: a vertex where the sign changes along an edge of a kept
    #    cube. The cubes that hold a voxel's edges start at it or one voxel below (the block and
    #    its -1 neighbours); the edges' far ends lie in the block or its +1 neighbours.
    out = np.empty((max(1024, 64 * (stop - start)), 3), dtype=np.float32)
    m = 0
    near = np.zeros((R + 1, R + 1, R + 1), dtype=np.bool_)  # cubes from voxel -1 to R - 1
    values = np.zeros((R + 1, R + 1, R + 1), dtype=np.float32)  # voxels 0 to R
    zero = np.float32(0.0)
    for j in range(start, stop):
        bx, by, bz = keys[j, 0] - low[0], keys[j, 1] - low[1], keys[j, 2] - low[2]
        for oz in range(2):
            for oy in range(2):
                for ox in range(2):
                    other = table[bx + ox - 1, by + oy - 1, bz + oz - 1]
                    for z in range(oz, 1 + oz * R):
                        for y in range(oy, 1 + oy * R):
                            for x in range(ox, 1 + ox * R):
                                near[z, y, x] = (
                                    other >= 0
                                    and kept[other, (z - 1) % R, (y - 1) % R, (x - 1) % R]
                                )
                    other = table[bx + ox, by + oy, bz + oz]
                    if other < 0:
                        continue  # such far ends belong to no kept cube: never read
                    z0, y0, x0 = oz * R, oy * R, ox * R
                    for z in range(z0, R + oz):
                        for y in range(y0, R + oy):
                            for x in range(x0, R + ox):
                                values[z, y, x] = tsdf[other, z - z0, y - y0, x - x0]
        if m + 3 * R * R * R > out.shape[0]:
            grown = np.empty((2 * out.shape[0] + 3 * R * R * R, 3), dtype=np.float32)
            grown[:m] = out[:m]
            out = grown
        gx, gy, gz = np.int64(keys[j, 0]) * R, np.int64(keys[j, 1]) * R, np.int64(keys[j, 2]) * R
        for z in range(R):
            for y in range(R):
                for x in range(R):
                    t = values[z, y, x]
                    below = t < zero
                    # near[] is offset by one: the cube starting at voxel (x, y, z) is
                    # near[z + 1, y + 1, x + 1].
                    on_x = (near[z + 1, y + 1, x + 1] or near[z + 1, y, x + 1]
                            or near[z, y + 1, x + 1] or near[z, y, x + 1])  # fmt: skip
                    on_y = (near[z + 1, y + 1, x + 1] or near[z + 1, y + 1, x]
                            or near[z, y + 1, x + 1] or near[z, y + 1, x])  # fmt: skip
                    on_z = (near[z + 1, y + 1, x + 1] or near[z + 1, y + 1, x]
                            or near[z + 1, y, x + 1] or near[z + 1, y, x])  # fmt: skip
                    cross_x = on_x and below != (values[z, y, x + 1] < zero)
                    cross_y = on_y and below != (values[z, y + 1, x] < zero)
                    cross_z = on_z and below != (values[z + 1, y, x] < zero)
                    if not (cross_x or cross_y or cross_z):
                        continue
                    fx, fy, fz = np.float32(gx + x), np.float32(gy + y), np.float32(gz + z)
                    if cross_x:
                        share = (zero - t) / (values[z, y, x + 1] - t)
                        out[m, 0] = voxel_size * (fx + share)
                        out[m, 1] = voxel_size * fy
                        out[m, 2] = voxel_size * fz
                        m += 1
                    if cross_y:
                        share = (zero - t) / (values[z, y + 1, x] - t)
                        out[m, 0] = voxel_size * fx
                        out[m, 1] = voxel_size * (fy + share)
                        out[m, 2] = voxel_size * fz
                        m += 1
                    if cross_z:
                        share = (zero - t) / (values[z + 1, y, x] - t)
                        out[m, 0] = voxel_size * fx
                        out[m, 1] = voxel_size * fy
                        out[m, 2] = voxel_size * (fz + share)
                        m += 1
    return out[:m].copy()
