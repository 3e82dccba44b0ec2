"""Triangulating a pattern and sewing its front and back panels into one triangle mesh.

The rest mesh is in the garment frame: ``x = u`` (metres), ``z = v`` (metres, up), the front
panel at ``y = +gap/2``, the back at ``y = -gap/2`` and the welded seam vertices at ``y = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from model_export.garments.patterns import SEAM, Pattern

FRONT, BACK, BOTH = 0, 1, 2
STIFF_REGION_SCALE = 0.15


@dataclass(frozen=True, eq=False)
class SewnMesh:
    """One garment as a single triangle mesh at rest.

    Attributes
    ----------
    vertices_m : (V, 3) float64, metres, garment frame.
    uv_m : (V, 2) float64, metres, pattern-plane coordinates of every vertex (rest geometry).
    faces : (F, 3) int32, outward-facing winding.
    panel : (V,) int8, FRONT, BACK or BOTH (a welded seam vertex).
    bend_scale : (V,) float64, bending-compliance multiplier (< 1 in stiff regions).
    landmarks : name -> vertex index (waist corners, shoulders, leg/sleeve ends, ...).
    openings : opening name -> (L,) int64 ordered boundary loop of vertex indices.
    edge_length_m : target mesh edge length.
    """

    vertices_m: np.ndarray
    uv_m: np.ndarray
    faces: np.ndarray
    panel: np.ndarray
    bend_scale: np.ndarray
    landmarks: dict[str, int]
    openings: dict[str, np.ndarray]
    edge_length_m: float


def _segments(outline: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return outline, np.roll(outline, -1, axis=0)


def _inside(points: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test, (N,) bool."""
    a, b = _segments(outline)
    px, py = points[:, None, 0], points[:, None, 1]
    crosses = (a[None, :, 1] > py) != (b[None, :, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[None, :, 0] + (py - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (
            b[None, :, 1] - a[None, :, 1]
        )
    return (np.sum(crosses & (px < x_at), axis=1) % 2) == 1


def _distance_to_edges(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, K) distance from every point to every segment a[k]-b[k]."""
    ab = b - a
    t = np.einsum("nkd,kd->nk", points[:, None, :] - a[None], ab) / np.sum(ab * ab, axis=1)
    t = np.clip(t, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2)


def _sample_boundary(pattern: Pattern, h: float) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Boundary points (B, 2) in CCW order, their seam flag (B,), their edge kind."""
    a, b = _segments(pattern.outline_m)
    kinds = pattern.edge_kinds
    pts, seam, kind = [], [], []
    for k in range(len(a)):
        n = _n_splits(pattern, h, k)
        for i in range(n):
            pts.append(a[k] + (i / n) * (b[k] - a[k]))
            corner_on_seam = i == 0 and kinds[k - 1] == SEAM
            seam.append(kinds[k] == SEAM or corner_on_seam)
            kind.append(kinds[k])
    return np.array(pts), np.array(seam), kind


def _interior_points(pattern: Pattern, h: float, rng: np.random.Generator) -> np.ndarray:
    lo, hi = pattern.outline_m.min(axis=0), pattern.outline_m.max(axis=0)
    dy = h * np.sqrt(3.0) / 2.0
    rows = np.arange(lo[1], hi[1] + dy, dy)
    cols = np.arange(lo[0] - h, hi[0] + h, h)
    grid = np.array([(c + 0.5 * h * (r % 2), y) for r, y in enumerate(rows) for c in cols])
    grid = grid + rng.uniform(-0.15 * h, 0.15 * h, size=grid.shape)
    grid = grid[_inside(grid, pattern.outline_m)]
    a, b = _segments(pattern.outline_m)
    return grid[_distance_to_edges(grid, a, b).min(axis=1) >= 0.6 * h]


def _seam_chords(tris: np.ndarray, seam: np.ndarray, n_boundary: int) -> np.ndarray:
    """Midpoint-worthy edges: not on the boundary but joining two seam vertices."""
    e = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    e = np.unique(e, axis=0)
    both = (e < n_boundary).all(axis=1)
    e = e[both]
    e = e[seam[e[:, 0]] & seam[e[:, 1]]]
    gap = e[:, 1] - e[:, 0]
    consecutive = (gap == 1) | (gap == n_boundary - 1)
    return e[~consecutive]


def triangulate_pattern(
    pattern: Pattern, edge_length_m: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Mesh one panel: boundary samples plus jittered hexagonal interior points, Delaunay.

    Returns
    -------
    points_uv_m : (P, 2) float64, metres; the first B are the boundary in CCW order.
    tris : (T, 3) int64, counter-clockwise in the pattern plane.
    seam : (B,) bool, boundary point lies on a seam.
    kinds : B edge kinds of the boundary points.
    """
    h = edge_length_m
    boundary, seam, kinds = _sample_boundary(pattern, h)
    extra = _interior_points(pattern, h, rng)
    nb = len(boundary)
    for _ in range(6):
        pts = np.concatenate([boundary, extra])
        # Far corners keep the boundary off the convex hull, where qhull drops collinear points.
        lo, hi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0
        far = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
        tris = Delaunay(np.concatenate([pts, far])).simplices
        tris = tris[(tris < len(pts)).all(axis=1)]
        tris = tris[_inside(pts[tris].mean(axis=1), pattern.outline_m)]
        chords = _seam_chords(tris, seam, nb) if pattern.two_panels else np.zeros((0, 2), int)
        if len(chords) == 0:
            break
        # A chord between two seam vertices would weld into a doubled face; split it.
        extra = np.concatenate([extra, pts[chords].mean(axis=1)])
    else:
        raise RuntimeError("could not split the seam chords of the triangulation")
    d = pts[tris]
    signed = (d[:, 1, 0] - d[:, 0, 0]) * (d[:, 2, 1] - d[:, 0, 1]) - (d[:, 1, 1] - d[:, 0, 1]) * (
        d[:, 2, 0] - d[:, 0, 0]
    )
    tris = np.where((signed < 0)[:, None], tris[:, [0, 2, 1]], tris)
    tris = tris[np.abs(signed) > 1e-4 * h * h]
    return pts, tris, seam, kinds


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Ordered vertex loops of the edges that belong to one face only."""
    half = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(half, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    border = half[counts[inv.ravel()] == 1]
    nxt = {int(a): int(b) for a, b in border}
    loops, seen = [], set()
    for start in sorted(nxt):
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def _bend_scale(pattern: Pattern, uv: np.ndarray, panel: np.ndarray) -> np.ndarray:
    scale = np.ones(len(uv))
    if pattern.placket_half_width_m > 0:
        scale[(panel == FRONT) & (np.abs(uv[:, 0]) < pattern.placket_half_width_m)] = (
            STIFF_REGION_SCALE
        )
    if pattern.collar_band_m > 0:
        a, b = _segments(pattern.outline_m)
        neck = np.array([k == "neck" for k in pattern.edge_kinds])
        near = _distance_to_edges(uv, a[neck], b[neck]).min(axis=1) < pattern.collar_band_m
        scale[near] = STIFF_REGION_SCALE
    return scale


def sew_panels(
    pattern: Pattern, edge_length_m: float, rng: np.random.Generator, gap_m: float = 0.012
) -> SewnMesh:
    """Triangulate ``pattern``, cut front and back, weld the seams; openings stay open."""
    pts, tris, seam, kinds = triangulate_pattern(pattern, edge_length_m, rng)
    n, nb = len(pts), len(seam)
    welded = np.zeros(n, dtype=bool)
    if pattern.two_panels:
        welded[:nb] = seam
        back_id = np.where(welded, np.arange(n), n + np.cumsum(~welded) - 1)
        back_only = np.flatnonzero(~welded)
        uv = np.concatenate([pts, pts[back_only]])
        panel = np.concatenate([np.where(welded, BOTH, FRONT), np.full(len(back_only), BACK)])
        faces = np.concatenate([tris[:, [0, 2, 1]], back_id[tris]])
    else:
        uv, panel, faces = pts, np.full(n, FRONT), tris[:, [0, 2, 1]]
    y = np.select([panel == FRONT, panel == BACK], [0.5 * gap_m, -0.5 * gap_m], 0.0)
    if not pattern.two_panels:
        y = np.zeros(len(uv))
    vertices = np.column_stack([uv[:, 0], y, uv[:, 1]])

    first = np.cumsum(
        [0] + [_n_splits(pattern, edge_length_m, k) for k in range(len(pattern.edge_kinds))]
    )
    landmarks = {name: int(first[k]) for name, k in pattern.corners.items()}
    point_kind = np.array(kinds, dtype=object)
    openings: dict[str, np.ndarray] = {}
    for loop in boundary_loops(faces):
        front_ids = loop[loop < nb]
        labels = [point_kind[i] for i in front_ids if not welded[i]]
        if not labels:
            raise RuntimeError("a boundary loop runs along a seam: the panels did not close")
        name = max(set(labels), key=labels.count)
        if name in openings:
            raise RuntimeError(f"opening {name!r} split into several loops")
        openings[name] = loop
    return SewnMesh(
        vertices_m=vertices,
        uv_m=uv,
        faces=faces.astype(np.int32),
        panel=panel.astype(np.int8),
        bend_scale=_bend_scale(pattern, uv, panel),
        landmarks=landmarks,
        openings=openings,
        edge_length_m=edge_length_m,
    )


def _n_splits(pattern: Pattern, h: float, k: int) -> int:
    a, b = _segments(pattern.outline_m)
    return max(1, int(np.ceil(np.linalg.norm(b[k] - a[k]) / h)))
