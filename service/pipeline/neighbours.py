"""k nearest neighbours of every point, the point itself first, in distance order.

`knn_indices` gives the neighbour lists of scipy's `cKDTree` (`knn_reference`, the definition),
found by a compiled search over a grid: a sampled 1024-point garment cloud in 1.3 ms against
the tree's 2.4, an encoder batch of four draws 7.3 -> 5.0 ms (in process, interleaved). The
lists are those of the exact nearest points by squared distance in float64, which both
compute; where two of a point's first k + 1 candidates lie at distances too close to tell
apart by rounding (within a relative 1e-9: duplicated points, a cloud on a lattice), the order
is the tree's own, so those rows are asked of it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from service.pipeline.compiled import compiled_ieee

CELL_POINTS = 2.0  # the grid's cells hold about this many points of a solid cloud on average
NEAR_TIE = 1e-9  # relative gap in squared distance below which two candidates count as tied
MIN_GRID_POINTS = 64  # smaller clouds are asked of the tree whole


def knn_indices(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of the k nearest points of each point, itself first, ascending distance.

    Parameters
    ----------
    points : (n, 3) float32, any unit.
    k : neighbourhood size including the point itself (k <= n).

    Returns
    -------
    (n, k) int64, the same as `knn_reference` (tested).
    """
    n = points.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"k must lie in [1, {n}], got {k}.")
    xyz = np.ascontiguousarray(points, dtype=np.float64)
    if n < MIN_GRID_POINTS or not np.isfinite(xyz).all():
        return knn_reference(points, k)
    extent = xyz.max(axis=0) - xyz.min(axis=0)
    box = float(np.prod(np.maximum(extent, extent.max() * 1e-3)))
    cell = (box * CELL_POINTS / n) ** (1.0 / 3.0)
    if not (math.isfinite(cell) and cell > 0.0):  # every point the same (or too far apart)
        return knn_reference(points, k)
    cells = np.ceil(extent / cell)
    if float(np.prod(np.maximum(cells, 1.0))) > 64.0 * n:
        return knn_reference(points, k)
    dims = np.maximum(cells.astype(np.int64), 1)
    idx = np.empty((n, k), dtype=np.int64)
    tied = np.zeros(n, dtype=np.bool_)
    _grid_knn(xyz, float(cell), dims, idx, tied)
    if tied.any():
        rows = np.flatnonzero(tied)
        idx[rows] = knn_reference(points, k, rows)
    return idx


def knn_reference(points: np.ndarray, k: int, rows: np.ndarray | None = None) -> np.ndarray:
    """scipy's `cKDTree` neighbour lists (of the points `rows`, default all), the point itself
    moved first where duplicates tie with it at distance 0."""
    n = points.shape[0]
    queries = np.arange(n) if rows is None else np.asarray(rows, dtype=np.int64)
    _, found = cKDTree(points).query(points[queries], k=k)
    idx = np.asarray(found, dtype=np.int64).reshape(len(queries), k)
    # Duplicate points tie at distance 0 with the point itself; the convention wants it first.
    for r in np.flatnonzero(idx[:, 0] != queries):
        own = queries[r]
        others = idx[r][idx[r] != own][: k - 1]
        idx[r] = np.concatenate(([own], others))
    return idx


def knn_batch(points: np.ndarray, k: int) -> np.ndarray:
    """knn_indices for a batch: (B, n, 3) float32 -> (B, n, k) int64."""
    return np.stack([knn_indices(p, k) for p in points])


@compiled_ieee
def _grid_knn(
    xyz: np.ndarray, cell: float, dims: np.ndarray, idx: np.ndarray, tied: np.ndarray
) -> None:
    """Each point's k nearest (idx, (n, k)), tied[q] where two of its first k + 1 are within
    NEAR_TIE of each other (their order is then the tree's to give). The points of a cell
    and its 26 neighbours are gathered once for every point of the cell; a point whose
    (k + 1)-th nearest among them could be beaten by one farther out searches shells of
    cells farther out (`_shell`) until none can."""
    n = xyz.shape[0]
    k = idx.shape[1]
    keep = min(k + 1, n)
    low = np.empty(3)
    for a in range(3):
        low[a] = xyz[:, a].min()
    ijk = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        for a in range(3):
            c = int(math.floor((xyz[i, a] - low[a]) / cell))
            ijk[i, a] = min(max(c, 0), dims[a] - 1)
    n_cells = dims[0] * dims[1] * dims[2]
    start = np.zeros(n_cells + 1, dtype=np.int64)
    key = np.empty(n, dtype=np.int64)
    for i in range(n):
        key[i] = (ijk[i, 0] * dims[1] + ijk[i, 1]) * dims[2] + ijk[i, 2]
        start[key[i] + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    fill = start[:n_cells].copy()
    members = np.empty(n, dtype=np.int64)
    for i in range(n):
        members[fill[key[i]]] = i
        fill[key[i]] += 1
    best = np.empty(keep, dtype=np.int64)
    best_d2 = np.empty(keep)
    near = np.empty(n, dtype=np.int64)
    near_xyz = np.empty((n, 3))
    for c in range(n_cells):
        if start[c] == start[c + 1]:
            continue
        q0 = members[start[c]]
        cx, cy, cz = ijk[q0, 0], ijk[q0, 1], ijk[q0, 2]
        m = 0
        for x in range(max(cx - 1, 0), min(cx + 1, dims[0] - 1) + 1):
            for y in range(max(cy - 1, 0), min(cy + 1, dims[1] - 1) + 1):
                for z in range(max(cz - 1, 0), min(cz + 1, dims[2] - 1) + 1):
                    o = (x * dims[1] + y) * dims[2] + z
                    for t in range(start[o], start[o + 1]):
                        p = members[t]
                        near[m] = p
                        near_xyz[m, 0] = xyz[p, 0]
                        near_xyz[m, 1] = xyz[p, 1]
                        near_xyz[m, 2] = xyz[p, 2]
                        m += 1
        for t in range(start[c], start[c + 1]):
            q = members[t]
            qx, qy, qz = xyz[q, 0], xyz[q, 1], xyz[q, 2]
            found = 0
            for j in range(m):
                dx = qx - near_xyz[j, 0]
                dy = qy - near_xyz[j, 1]
                dz = qz - near_xyz[j, 2]
                d2 = dx * dx + dy * dy + dz * dz
                found = _offer(near[j], d2, best, best_d2, found)
            if found < keep or best_d2[keep - 1] >= _margin2(xyz[q], ijk[q], 1, low, cell, dims):
                # The cube searched so far is shells 0 and 1: go on from shell 2.
                r = 2
                while True:
                    found = _shell(xyz, q, ijk[q], r, dims, start, members, best, best_d2, found)
                    if r >= max(dims[0], max(dims[1], dims[2])):
                        break
                    if found == keep and best_d2[keep - 1] < _margin2(xyz[q], ijk[q], r, low,
                                                                     cell, dims):  # fmt: skip
                        break
                    r += 1
            for j in range(k):
                idx[q, j] = best[j]
            for j in range(1, keep):
                if best_d2[j] - best_d2[j - 1] <= NEAR_TIE * best_d2[j]:
                    tied[q] = True
            if best[0] != q:
                tied[q] = True


@compiled_ieee
def _offer(p: int, d2: float, best: np.ndarray, best_d2: np.ndarray, found: int) -> int:
    """Insert candidate p at squared distance d2 into the sorted list best (its length kept);
    returns how many the list now holds."""
    keep = best.shape[0]
    if found == keep and d2 >= best_d2[keep - 1]:
        return found
    at = found if found < keep else keep - 1
    while at > 0 and best_d2[at - 1] > d2:
        best[at] = best[at - 1]
        best_d2[at] = best_d2[at - 1]
        at -= 1
    best[at] = p
    best_d2[at] = d2
    return found + 1 if found < keep else found


@compiled_ieee
def _shell(
    xyz: np.ndarray,
    q: int,
    c: np.ndarray,
    r: int,
    dims: np.ndarray,
    start: np.ndarray,
    members: np.ndarray,
    best: np.ndarray,
    best_d2: np.ndarray,
    found: int,
) -> int:
    """Offer q every point of shell r around its cell c: the cells of the cube [c - r, c + r]
    not in the one before."""
    qx, qy, qz = xyz[q, 0], xyz[q, 1], xyz[q, 2]
    for x in range(max(c[0] - r, 0), min(c[0] + r, dims[0] - 1) + 1):
        for y in range(max(c[1] - r, 0), min(c[1] + r, dims[1] - 1) + 1):
            inner = abs(x - c[0]) < r and abs(y - c[1]) < r
            for z in range(max(c[2] - r, 0), min(c[2] + r, dims[2] - 1) + 1):
                if inner and abs(z - c[2]) < r:
                    continue
                o = (x * dims[1] + y) * dims[2] + z
                for t in range(start[o], start[o + 1]):
                    p = members[t]
                    dx = qx - xyz[p, 0]
                    dy = qy - xyz[p, 1]
                    dz = qz - xyz[p, 2]
                    found = _offer(p, dx * dx + dy * dy + dz * dz, best, best_d2, found)
    return found


@compiled_ieee
def _margin2(
    point: np.ndarray, c: np.ndarray, r: int, low: np.ndarray, cell: float, dims: np.ndarray
) -> float:
    """The squared distance below which no point outside the cube of cells [c - r, c + r] can
    lie from `point` (inside cell c): to the cube's nearest face, a face at the grid's edge
    having nothing beyond it (inf where none has), shrunk by a relative 1e-9 against the
    rounding of the cells' bounds."""
    margin = math.inf
    for a in range(3):
        if c[a] - r > 0:
            margin = min(margin, point[a] - (low[a] + (c[a] - r) * cell))
        if c[a] + r < dims[a] - 1:
            margin = min(margin, low[a] + (c[a] + r + 1) * cell - point[a])
    if margin == math.inf:
        return math.inf
    margin = max(margin, 0.0) * (1.0 - 1e-9)
    return margin * margin
