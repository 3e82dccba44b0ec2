"""Fast Point Feature Histograms (Rusu et al. 2009) of an oriented cloud, as open3d computes them.

The same histograms as open3d 0.20's `pipelines.registration.compute_fpfh_feature` with a hybrid
search (tested bit for bit), compiled by numba: a scene's descriptor cloud in 10-16 ms of wall
time and 18-19 ms of CPU on two threads, against open3d's 22-23 and 43
(`benchmarks/descriptors.py`). open3d's rule, read from its source and written again here:

- neighbours: the `max_nn` nearest points by squared distance ((dx dx + dy dy) + dz dz, the
  query minus the point, float64), of those the ones closer than `radius` (d2 < radius radius),
  nearest first; the first is taken to be the point itself and skipped. Where two are at
  exactly the same distance, open3d's k-d tree orders them (and picks the one kept at the
  max_nn-th place), so those queries are asked of it (`_tree_order`);
- SPFH of a point: for each neighbour the pair features (alpha, phi, theta) of Rusu's Darboux
  frame, the frame put on the end whose normal makes the smaller angle with the line between
  them, each binned into 11 and counted 100 / (neighbours - 1) times;
- FPFH: the neighbours' SPFH weighted by 1 / d2 and summed, each 11-bin third scaled to sum to
  100, plus the point's own SPFH.

A point with no neighbour but itself has an all-zero histogram. A cloud with a non-finite
coordinate or normal, or too wide for the grid's cell keys, is handed to open3d whole.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import numpy as np

from service.open3d_lean import o3d
from service.pipeline.compiled import compiled_ieee

BINS = 11  # per pair feature; a histogram has 3 * BINS
MAX_CELLS = 2.0**40  # grid cells whose keys stay far inside int64


def fpfh_histograms(
    points: np.ndarray,
    normals: np.ndarray,
    radius: float,
    max_nn: int,
    map_parts: Callable[..., Iterable[None]] = map,
) -> np.ndarray:
    """The FPFH of every point of an oriented cloud.

    Parameters
    ----------
    points, normals : (N, 3) float64; normals of unit length.
    radius : the neighbourhood's radius, in the points' unit.
    max_nn : at most this many neighbours, the point itself included.
    map_parts : how the two halves of each pass run: `map` in turn, or a thread pool's `map`
        side by side (the kernels release the GIL; every row is computed alone, so the bits are
        the same either way).

    Returns
    -------
    (N, 33) float64, C order (the layout of open3d's `np.asarray(feature.data).T`, so numpy's
    reductions over it add in the same order): each 11-bin third sums to 200 (the neighbours'
    part scaled to 100, the point's own SPFH part 100), or the row is zero where the point has
    no neighbour but itself.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    normals = np.ascontiguousarray(normals, dtype=np.float64)
    n = len(points)
    if n == 0:
        return np.zeros((0, 3 * BINS))
    found = (
        hybrid_neighbours(points, radius, max_nn, map_parts) if np.isfinite(normals).all() else None
    )
    if found is None:
        return open3d_histograms(points, normals, radius, max_nn)
    indices, distance2, counts = found
    spfh = np.zeros((n, 3 * BINS))
    out = np.zeros((n, 3 * BINS))
    halves = [(0, n // 2), (n // 2, n)]

    def run(kernel: Callable[..., None], *args: object) -> None:
        list(map_parts(lambda part: kernel(*args, *part), halves))

    run(_spfh, points, normals, indices, counts, spfh)
    run(_fpfh, spfh, indices, distance2, counts, out)
    return out


def hybrid_neighbours(
    points: np.ndarray,
    radius: float,
    max_nn: int,
    map_parts: Callable[..., Iterable[None]] = map,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Every point's neighbours as open3d's hybrid search gives them (the rule in the module's
    docstring): (N, max_nn) indices and squared distances, nearest first, and (N,) how many are
    valid, the halves of the search by `map_parts`. None where a coordinate is not finite or the
    cloud is too wide for the grid's cell keys: the caller hands it to open3d whole.

    points : (N, 3) float64, C order, N > 0.
    """
    n = len(points)
    finite = bool(np.isfinite(points).all())
    cells = (points.max(axis=0) - points.min(axis=0)) / radius + 2 if finite else None
    if cells is None or float(np.prod(cells)) > MAX_CELLS:
        return None
    ijk, dims, order, sorted_keys = _grid(points, float(radius))
    indices = np.zeros((n, max_nn), dtype=np.int64)
    distance2 = np.zeros((n, max_nn))
    counts = np.zeros(n, dtype=np.int64)
    tied = np.zeros(n, dtype=np.bool_)
    r = float(radius)
    list(map_parts(lambda h: _neighbours(points, r, ijk, dims, order, sorted_keys, indices,
                                         distance2, counts, tied, *h),
                   [(0, n // 2), (n // 2, n)]))  # fmt: skip
    if tied.any():
        _tree_order(points, radius, max_nn, np.flatnonzero(tied), indices, distance2, counts)
    return indices, distance2, counts


def open3d_histograms(
    points: np.ndarray, normals: np.ndarray, radius: float, max_nn: int
) -> np.ndarray:
    """open3d's own `compute_fpfh_feature` of the oriented cloud, in `fpfh_histograms`' layout:
    the reference, and the path for clouds the grid does not take."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.normals = o3d.utility.Vector3dVector(normals)
    search = o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn)
    feature = o3d.pipelines.registration.compute_fpfh_feature(cloud, search)
    return np.ascontiguousarray(np.asarray(feature.data).T)


def _tree_order(
    points: np.ndarray,
    radius: float,
    max_nn: int,
    queries: np.ndarray,
    indices: np.ndarray,
    distance2: np.ndarray,
    counts: np.ndarray,
) -> None:
    """open3d's own neighbour lists for the queries where two candidates are at exactly the same
    distance: its k-d tree sets their order, and at the max_nn-th place which one is kept.
    Clouds whose coordinates were rounded (a float16 store, a voxel grid) have a few such
    queries: 11 of 1,229 on a stored garment cloud."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    tree = o3d.geometry.KDTreeFlann(cloud)
    for q in queries:
        k, found, d2 = tree.search_hybrid_vector_3d(points[q], radius, max_nn)
        counts[q] = k
        indices[q, :k] = np.asarray(found)
        distance2[q, :k] = np.asarray(d2)


@compiled_ieee
def _grid(
    points: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cells a little wider than `radius` (so a neighbour is never two cells away): each point's
    (N, 3) cell, the grid's (3,) size, and the points in cell order with their cell keys."""
    n = points.shape[0]
    cell = radius * (1.0 + 1e-9)
    ijk = np.empty((n, 3), dtype=np.int64)
    dims = np.empty(3, dtype=np.int64)
    for a in range(3):
        lo = points[:, a].min()
        for i in range(n):
            ijk[i, a] = int(math.floor((points[i, a] - lo) / cell))
        dims[a] = ijk[:, a].max() + 1
    keys = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.argsort(keys)
    return ijk, dims, order, keys[order]


SORT_BUCKETS = 128  # a query's candidates are bucketed by distance, then sorted per bucket


@compiled_ieee
def _neighbours(
    points: np.ndarray,
    radius: float,
    ijk: np.ndarray,
    dims: np.ndarray,
    order: np.ndarray,
    sorted_keys: np.ndarray,
    indices: np.ndarray,
    distance2: np.ndarray,
    counts: np.ndarray,
    tied: np.ndarray,
    start: int,
    stop: int,
) -> None:
    """Rows start..stop of each point's neighbours, nearest first: indices and squared distances
    (N, max_nn), how many are valid, and whether two of the first max_nn + 1 candidates tie
    (their order is then open3d's k-d tree's, which the distances do not give)."""
    n = points.shape[0]
    max_nn = indices.shape[1]
    r2 = radius * radius
    found = np.empty(n, dtype=np.int64)
    found_d2 = np.empty(n)
    ranked = np.empty(n, dtype=np.int64)
    first_in = np.empty(SORT_BUCKETS + 1, dtype=np.int64)
    fill = np.empty(SORT_BUCKETS, dtype=np.int64)
    bucket = np.empty(n, dtype=np.int64)
    scale = SORT_BUCKETS / r2
    for q in range(start, stop):
        qx, qy, qz = points[q, 0], points[q, 1], points[q, 2]
        c = 0
        for cx in range(max(ijk[q, 0] - 1, 0), min(ijk[q, 0] + 2, dims[0])):
            for cy in range(max(ijk[q, 1] - 1, 0), min(ijk[q, 1] + 2, dims[1])):
                column = (cx * dims[1] + cy) * dims[2]  # cells (cx, cy, z) have keys column + z
                s = np.searchsorted(sorted_keys, column + max(ijk[q, 2] - 1, 0))
                end = np.searchsorted(sorted_keys, column + min(ijk[q, 2] + 2, dims[2]))
                for t in range(s, end):
                    p = order[t]
                    dx = qx - points[p, 0]
                    dy = qy - points[p, 1]
                    dz = qz - points[p, 2]
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 < r2:
                        found[c] = p
                        found_d2[c] = d2
                        c += 1
        # Sort by distance: a counting pass over buckets (the bucket rises with d2), then an
        # insertion sort within each (a handful of candidates).
        first_in[:] = 0
        for m in range(c):
            bucket[m] = min(int(found_d2[m] * scale), SORT_BUCKETS - 1)
            first_in[bucket[m] + 1] += 1
        for b in range(SORT_BUCKETS):
            first_in[b + 1] += first_in[b]
        fill[:] = first_in[:SORT_BUCKETS]
        for m in range(c):
            at = fill[bucket[m]]
            fill[bucket[m]] += 1
            while at > first_in[bucket[m]] and found_d2[ranked[at - 1]] > found_d2[m]:
                ranked[at] = ranked[at - 1]
                at -= 1
            ranked[at] = m
        keep = min(c, max_nn)
        for k in range(keep):
            indices[q, k] = found[ranked[k]]
            distance2[q, k] = found_d2[ranked[k]]
        counts[q] = keep
        for k in range(1, min(c, max_nn + 1)):
            if found_d2[ranked[k]] == found_d2[ranked[k - 1]]:
                tied[q] = True
                break


@compiled_ieee
def _spfh(
    points: np.ndarray,
    normals: np.ndarray,
    indices: np.ndarray,
    counts: np.ndarray,
    spfh: np.ndarray,
    start: int,
    stop: int,
) -> None:
    """Rows start..stop of each point's simplified histogram over its neighbours (the first,
    itself, skipped). (The pair j -> i often has the same features as i -> j, but finding it in
    j's list cost more than computing it again: 10.7 against 6.9 ms, measured.)"""
    for i in range(start, stop):
        k_n = counts[i]
        if k_n <= 1:
            continue
        increment = 100.0 / (k_n - 1)
        for k in range(1, k_n):
            j = indices[i, k]
            packed = _pair_bins(
                points[i, 0], points[i, 1], points[i, 2],
                normals[i, 0], normals[i, 1], normals[i, 2],
                points[j, 0], points[j, 1], points[j, 2],
                normals[j, 0], normals[j, 1], normals[j, 2],
            )  # fmt: skip
            spfh[i, packed & 15] += increment
            spfh[i, BINS + ((packed >> 4) & 15)] += increment
            spfh[i, 2 * BINS + (packed >> 8)] += increment


@compiled_ieee
def _bin(h: float) -> int:
    b = int(h)
    return 0 if b < 0 else (BINS - 1 if b >= BINS else b)


@compiled_ieee
def _pair_bins(
    p1x: float, p1y: float, p1z: float, n1x: float, n1y: float, n1z: float,
    p2x: float, p2y: float, p2z: float, n2x: float, n2y: float, n2z: float,
) -> int:  # fmt: skip
    """The bins of a pair of oriented points' features (alpha, phi, theta), packed as
    alpha | phi << 4 | theta << 8. The features are (0, 0, 0) where the points coincide or the
    line between them lies along the frame's normal.

    open3d's source puts the frame on the end whose normal makes the smaller angle with the
    line, acos(|cos 1|) > acos(|cos 2|). Its build behaves as |cos 1| < |cos 2| does, which is
    what is computed here: where two cosines a few ulps apart round to the same acos in glibc
    it still orders them, and a cosine past 1 by rounding (glibc's acos: NaN) still counts as
    the larger (both found on pairs of points, tested)."""
    dx, dy, dz = p2x - p1x, p2y - p1y, p2z - p1z
    alpha = phi = theta = 0.0
    norm = math.sqrt(dx * dx + dy * dy + dz * dz)
    if norm != 0.0:
        angle1 = (n1x * dx + n1y * dy + n1z * dz) / norm
        angle2 = (n2x * dx + n2y * dy + n2z * dz) / norm
        c1, c2 = abs(angle1), abs(angle2)
        if c1 < c2:
            n1x, n1y, n1z, n2x, n2y, n2z = n2x, n2y, n2z, n1x, n1y, n1z
            dx, dy, dz = -dx, -dy, -dz
            theta = -angle2
        else:
            theta = angle1
        vx = dy * n1z - dz * n1y
        vy = dz * n1x - dx * n1z
        vz = dx * n1y - dy * n1x
        v_norm = math.sqrt(vx * vx + vy * vy + vz * vz)
        if v_norm != 0.0:
            vx, vy, vz = vx / v_norm, vy / v_norm, vz / v_norm
            wx = n1y * vz - n1z * vy
            wy = n1z * vx - n1x * vz
            wz = n1x * vy - n1y * vx
            phi = vx * n2x + vy * n2y + vz * n2z
            alpha = math.atan2(wx * n2x + wy * n2y + wz * n2z, n1x * n2x + n1y * n2y + n1z * n2z)
        else:
            theta = 0.0
    b0 = _bin(math.floor(11.0 * (alpha + math.pi) / (2.0 * math.pi)))
    b1 = _bin(math.floor(11.0 * (phi + 1.0) * 0.5))
    b2 = _bin(math.floor(11.0 * (theta + 1.0) * 0.5))
    return b0 | (b1 << 4) | (b2 << 8)


@compiled_ieee
def _fpfh(
    spfh: np.ndarray,
    indices: np.ndarray,
    distance2: np.ndarray,
    counts: np.ndarray,
    out: np.ndarray,
    start: int,
    stop: int,
) -> None:
    """Rows start..stop: the neighbours' SPFH weighted by 1 / d2, each third scaled to sum to
    100, plus the point's own. The sums run in open3d's order (neighbour by neighbour, bin by
    bin, one sum per third); the divisions of a neighbour's 33 bins are independent, so they
    run as one vectorised loop."""
    width = spfh.shape[1]  # a run-time bound: numba vectorises the loops over it
    value = np.empty(width)
    for i in range(start, stop):
        k_n = counts[i]
        if k_n <= 1:
            continue
        t0 = t1 = t2 = 0.0
        row = out[i]
        for k in range(1, k_n):
            d2 = distance2[i, k]
            if d2 == 0.0:
                continue
            neighbour = spfh[indices[i, k]]
            for b in range(width):
                value[b] = neighbour[b] / d2
            for b in range(width):
                row[b] += value[b]
            for b in range(BINS):
                t0 += value[b]
                t1 += value[BINS + b]
                t2 += value[2 * BINS + b]
        t0 = 100.0 / t0 if t0 != 0.0 else 0.0
        t1 = 100.0 / t1 if t1 != 0.0 else 0.0
        t2 = 100.0 / t2 if t2 != 0.0 else 0.0
        for b in range(BINS):
            row[b] = row[b] * t0 + spfh[i, b]
            row[BINS + b] = row[BINS + b] * t1 + spfh[i, BINS + b]
            row[2 * BINS + b] = row[2 * BINS + b] * t2 + spfh[i, 2 * BINS + b]
