"""Surface normals of a cloud, as open3d's `estimate_normals` computes them, compiled.

The same normals as open3d 0.20's `PointCloud.estimate_normals` with a hybrid search and its
fast eigen-solver (tested bit for bit; the same on 600 stored wide-set clouds), without open3d's
hold on the GIL: a descriptor cloud's in 1.8-2.0 ms on one thread against open3d's 2.4-2.7, and
the describe stage 12.35 -> 10.58 ms with its halves on the pool (in process, interleaved).
open3d's rule, read from its source and written again here:

- neighbours: those of its hybrid search, nearest first (`fpfh`'s search, which gives them bit
  for bit, asking open3d's k-d tree where two tie);
- covariance of a point with 3 neighbours or more (itself included): the nine cumulants
  (x, y, z, xx, xy, xz, yy, yz, zz) summed over the neighbours in that order, divided by their
  count, and cov_ab = <ab> - <a><b>; with fewer, the identity;
- the normal: the eigenvector of the covariance's smallest eigenvalue by Geometric Tools'
  robust 3x3 solver as open3d writes it (`FastEigen3x3`: the matrix scaled by its largest
  entry, the eigenvalues from the trigonometric solution, the eigenvectors from cross products
  of its rows); where the solver gives the zero vector, (0, 0, 1).

All in float64 in open3d's order, without fused multiply-adds (numba's default).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from service.open3d_lean import o3d
from service.pipeline.compiled import compiled_ieee
from service.pipeline.fpfh import hybrid_neighbours

TWO_THIRDS_PI = 2.09439510239319549  # open3d's constant


def estimate_normals(
    points: np.ndarray,
    radius: float,
    max_nn: int,
    map_parts: Callable[..., Iterable[Any]] = map,
) -> np.ndarray:
    """The unit normals open3d estimates for `points` ((N, 3) float64) with a hybrid search of
    `radius` and `max_nn`: (N, 3) float64. map_parts runs the two halves of the neighbour
    search and of the solver (`map` in turn, a pool's side by side: the same bits)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    n = len(points)
    if n == 0:
        return np.zeros((0, 3))
    found = hybrid_neighbours(points, radius, max_nn, map_parts)
    if found is None:
        return open3d_normals(points, radius, max_nn)
    indices, _, counts = found
    normals = np.zeros((n, 3))
    halves = [(0, n // 2), (n // 2, n)]
    list(map_parts(lambda h: _normals(points, indices, counts, normals, *h), halves))
    return normals


def open3d_normals(points: np.ndarray, radius: float, max_nn: int) -> np.ndarray:
    """open3d's own `estimate_normals` of the points: the reference, and the path for clouds
    the grid does not take."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    return np.asarray(cloud.normals).copy()


@compiled_ieee
def _normals(
    points: np.ndarray,
    indices: np.ndarray,
    counts: np.ndarray,
    normals: np.ndarray,
    start: int,
    stop: int,
) -> None:
    """Rows start..stop of the normals, from each point's neighbour list."""
    cov = np.empty((3, 3))
    for i in range(start, stop):
        k_n = counts[i]
        if k_n >= 3:
            c0 = c1 = c2 = c3 = c4 = c5 = c6 = c7 = c8 = 0.0
            for k in range(k_n):
                j = indices[i, k]
                x, y, z = points[j, 0], points[j, 1], points[j, 2]
                c0 += x
                c1 += y
                c2 += z
                c3 += x * x
                c4 += x * y
                c5 += x * z
                c6 += y * y
                c7 += y * z
                c8 += z * z
            m = float(k_n)
            c0, c1, c2, c3, c4 = c0 / m, c1 / m, c2 / m, c3 / m, c4 / m
            c5, c6, c7, c8 = c5 / m, c6 / m, c7 / m, c8 / m
            cov[0, 0] = c3 - c0 * c0
            cov[1, 1] = c6 - c1 * c1
            cov[2, 2] = c8 - c2 * c2
            cov[0, 1] = cov[1, 0] = c4 - c0 * c1
            cov[0, 2] = cov[2, 0] = c5 - c0 * c2
            cov[1, 2] = cov[2, 1] = c7 - c1 * c2
        else:
            cov[:, :] = 0.0
            cov[0, 0] = cov[1, 1] = cov[2, 2] = 1.0
        nx, ny, nz = _fast_eigen(cov)
        if math.sqrt(nx * nx + ny * ny + nz * nz) == 0.0:
            nx, ny, nz = 0.0, 0.0, 1.0
        normals[i, 0] = nx
        normals[i, 1] = ny
        normals[i, 2] = nz


@compiled_ieee
def _cross(
    a0: float, a1: float, a2: float, b0: float, b1: float, b2: float
) -> tuple[float, float, float]:
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@compiled_ieee
def _eigenvector0(a: np.ndarray, value: float) -> tuple[float, float, float]:
    """The eigenvector of `value` from the largest cross product of two rows of a - value I."""
    r0 = (a[0, 0] - value, a[0, 1], a[0, 2])
    r1 = (a[0, 1], a[1, 1] - value, a[1, 2])
    r2 = (a[0, 2], a[1, 2], a[2, 2] - value)
    x01 = _cross(r0[0], r0[1], r0[2], r1[0], r1[1], r1[2])
    x02 = _cross(r0[0], r0[1], r0[2], r2[0], r2[1], r2[2])
    x12 = _cross(r1[0], r1[1], r1[2], r2[0], r2[1], r2[2])
    d0 = (x01[0] * x01[0] + x01[1] * x01[1]) + x01[2] * x01[2]
    d1 = (x02[0] * x02[0] + x02[1] * x02[1]) + x02[2] * x02[2]
    d2 = (x12[0] * x12[0] + x12[1] * x12[1]) + x12[2] * x12[2]
    d_max, i_max = d0, 0
    if d1 > d_max:
        d_max, i_max = d1, 1
    if d2 > d_max:
        i_max = 2
    if i_max == 0:
        s = math.sqrt(d0)
        return x01[0] / s, x01[1] / s, x01[2] / s
    if i_max == 1:
        s = math.sqrt(d1)
        return x02[0] / s, x02[1] / s, x02[2] / s
    s = math.sqrt(d2)
    return x12[0] / s, x12[1] / s, x12[2] / s


@compiled_ieee
def _eigenvector1(
    a: np.ndarray, e0: tuple[float, float, float], value: float
) -> tuple[float, float, float]:
    """The eigenvector of `value` orthogonal to e0, in the plane orthogonal to it."""
    if abs(e0[0]) > abs(e0[1]):
        inv = 1.0 / math.sqrt(e0[0] * e0[0] + e0[2] * e0[2])
        u = (-e0[2] * inv, 0.0, e0[0] * inv)
    else:
        inv = 1.0 / math.sqrt(e0[1] * e0[1] + e0[2] * e0[2])
        u = (0.0, e0[2] * inv, -e0[1] * inv)
    v = _cross(e0[0], e0[1], e0[2], u[0], u[1], u[2])
    au0 = (a[0, 0] * u[0] + a[0, 1] * u[1]) + a[0, 2] * u[2]
    au1 = (a[0, 1] * u[0] + a[1, 1] * u[1]) + a[1, 2] * u[2]
    au2 = (a[0, 2] * u[0] + a[1, 2] * u[1]) + a[2, 2] * u[2]
    av0 = (a[0, 0] * v[0] + a[0, 1] * v[1]) + a[0, 2] * v[2]
    av1 = (a[0, 1] * v[0] + a[1, 1] * v[1]) + a[1, 2] * v[2]
    av2 = (a[0, 2] * v[0] + a[1, 2] * v[1]) + a[2, 2] * v[2]
    m00 = ((u[0] * au0 + u[1] * au1) + u[2] * au2) - value
    m01 = (u[0] * av0 + u[1] * av1) + u[2] * av2
    m11 = ((v[0] * av0 + v[1] * av1) + v[2] * av2) - value
    a00, a01, a11 = abs(m00), abs(m01), abs(m11)
    if a00 >= a11:
        if max(a00, a01) > 0:
            m00, m01 = _unit_pair(m00, m01)
            return _combine(m01, u, m00, v)
        return u
    if max(a11, a01) > 0:
        m11, m01 = _unit_pair(m11, m01)
        return _combine(m11, u, m01, v)
    return u


@compiled_ieee
def _unit_pair(m: float, m01: float) -> tuple[float, float]:
    """(m, m01) scaled to unit length as open3d scales them: by the larger in magnitude."""
    if abs(m) >= abs(m01):
        m01 /= m
        m = 1.0 / math.sqrt(1.0 + m01 * m01)
        m01 *= m
    else:
        m /= m01
        m01 = 1.0 / math.sqrt(1.0 + m * m)
        m *= m01
    return m, m01


@compiled_ieee
def _combine(
    s: float, u: tuple[float, float, float], t: float, v: tuple[float, float, float]
) -> tuple[float, float, float]:
    """s u - t v, component by component."""
    return s * u[0] - t * v[0], s * u[1] - t * v[1], s * u[2] - t * v[2]


@compiled_ieee
def _fast_eigen(cov: np.ndarray) -> tuple[float, float, float]:
    """open3d's FastEigen3x3: the eigenvector of the smallest eigenvalue (or zero)."""
    top = cov[0, 0]
    for r in range(3):
        for c in range(3):
            if cov[r, c] > top:
                top = cov[r, c]
    if top == 0.0:
        return 0.0, 0.0, 0.0
    a = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            a[r, c] = cov[r, c] / top
    norm = (a[0, 1] * a[0, 1] + a[0, 2] * a[0, 2]) + a[1, 2] * a[1, 2]
    if norm > 0:
        q = ((a[0, 0] + a[1, 1]) + a[2, 2]) / 3.0
        b00, b11, b22 = a[0, 0] - q, a[1, 1] - q, a[2, 2] - q
        p = math.sqrt((((b00 * b00 + b11 * b11) + b22 * b22) + norm * 2.0) / 6.0)
        c00 = b11 * b22 - a[1, 2] * a[1, 2]
        c01 = a[0, 1] * b22 - a[1, 2] * a[0, 2]
        c02 = a[0, 1] * a[1, 2] - b11 * a[0, 2]
        det = ((b00 * c00 - a[0, 1] * c01) + a[0, 2] * c02) / ((p * p) * p)
        half = det * 0.5
        half = min(max(half, -1.0), 1.0)
        angle = math.acos(half) / 3.0
        beta2 = math.cos(angle) * 2.0
        beta0 = math.cos(angle + TWO_THIRDS_PI) * 2.0
        beta1 = -(beta0 + beta2)
        e0, e1, e2 = q + p * beta0, q + p * beta1, q + p * beta2
        # From the eigenvalue farthest from the middle one: the largest where the determinant
        # is not negative, else the smallest.
        first, other = (e2, e0) if half >= 0 else (e0, e2)
        w = _eigenvector0(a, first)
        if first < other and first < e1:
            return w
        v1 = _eigenvector1(a, w, e1)
        if e1 < e0 and e1 < e2:
            return v1
        if half >= 0:
            return _cross(v1[0], v1[1], v1[2], w[0], w[1], w[2])
        return _cross(w[0], w[1], w[2], v1[0], v1[1], v1[2])
    d0, d1, d2 = a[0, 0] * top, a[1, 1] * top, a[2, 2] * top
    if d0 < d1 and d0 < d2:
        return 1.0, 0.0, 0.0
    if d1 < d0 and d1 < d2:
        return 0.0, 1.0, 0.0
    return 0.0, 0.0, 1.0
