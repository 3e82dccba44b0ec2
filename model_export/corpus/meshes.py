"""Triangle-mesh building blocks for the procedural shape families.

Every block returns a :class:`Mesh` in metres-free model units (the corpus normalises each shape
into the unit ball afterwards), z up. Meshes need not be watertight or free of
self-intersections: they are only ever sampled by area.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Mesh:
    """A triangle soup.

    Attributes
    ----------
    vertices : (V, 3) float64, model units, z up
    faces : (F, 3) int64, indices into ``vertices``
    """

    vertices: FloatArray
    faces: NDArray[np.int64]


def merge(meshes: Iterable[Mesh]) -> Mesh:
    """Concatenate meshes into one, re-indexing the faces."""
    vertices, faces, offset = [], [], 0
    for mesh in meshes:
        vertices.append(mesh.vertices)
        faces.append(mesh.faces + offset)
        offset += len(mesh.vertices)
    return Mesh(np.concatenate(vertices), np.concatenate(faces).astype(np.int64))


def rotation(axis: str, angle_rad: float) -> FloatArray:
    """(3, 3) float64 rotation matrix by ``angle_rad`` about the x, y or z axis."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    matrix = np.eye(3)
    matrix[i, i], matrix[i, j], matrix[j, i], matrix[j, j] = c, -s, s, c
    return matrix


def transformed(
    mesh: Mesh,
    *,
    scale: ArrayLike = 1.0,
    rotation_matrix: FloatArray | None = None,
    translation: ArrayLike = (0.0, 0.0, 0.0),
) -> Mesh:
    """Scale (per axis), then rotate, then translate the vertices."""
    vertices = mesh.vertices * np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    if rotation_matrix is not None:
        vertices = vertices @ rotation_matrix.T
    return Mesh(vertices + np.asarray(translation, dtype=np.float64), mesh.faces)


def grid_surface(points: FloatArray, *, wrap_rows: bool = False, wrap_cols: bool = False) -> Mesh:
    """Triangulate a parametric surface sampled on a grid.

    Parameters
    ----------
    points : (R, C, 3) float64
        Surface points; neighbouring grid cells become two triangles each.
    wrap_rows, wrap_cols : bool
        Join the last row (column) to the first, for closed directions.
    """
    R, C, _ = points.shape
    rows = np.arange(R if wrap_rows else R - 1)
    cols = np.arange(C if wrap_cols else C - 1)
    i, j = np.meshgrid(rows, cols, indexing="ij")
    a = i * C + j
    b = ((i + 1) % R) * C + j
    c = ((i + 1) % R) * C + (j + 1) % C
    d = i * C + (j + 1) % C
    faces = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    return Mesh(points.reshape(-1, 3).astype(np.float64), faces.astype(np.int64))


def lathe(radii: ArrayLike, heights: ArrayLike, *, segments: int = 32, caps: bool = True) -> Mesh:
    """Surface of revolution about the z axis from a (radius, height) profile polyline.

    Parameters
    ----------
    radii, heights : (N,) float
        The profile, in order; it may fold back on itself (walls with a thickness).
    caps : bool
        Close both ends with discs (a profile point on the axis is added at each end).
    """
    r = np.asarray(radii, dtype=np.float64)
    z = np.asarray(heights, dtype=np.float64)
    if caps:
        r = np.concatenate([[0.0], r, [0.0]])
        z = np.concatenate([[z[0]], z, [z[-1]]])
    theta = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    grid = np.stack(
        [
            r[:, None] * np.cos(theta),
            r[:, None] * np.sin(theta),
            np.repeat(z[:, None], segments, 1),
        ],
        axis=-1,
    )
    return grid_surface(grid, wrap_cols=True)


def box(size: ArrayLike, center: ArrayLike = (0.0, 0.0, 0.0)) -> Mesh:
    """Axis-aligned cuboid of edge lengths ``size`` (3,) centred at ``center`` (3,)."""
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    faces = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ],
        dtype=np.int64,
    )
    vertices = corners * np.asarray(size, dtype=np.float64) + np.asarray(center, dtype=np.float64)
    return Mesh(vertices, faces)


def cylinder(
    radius: float, height: float, *, segments: int = 24, center: ArrayLike = (0, 0, 0)
) -> Mesh:
    """Capped cylinder along z, centred at ``center``."""
    mesh = lathe([radius, radius], [-height / 2, height / 2], segments=segments)
    return transformed(mesh, translation=center)


def sphere(radius: float = 1.0, *, center: ArrayLike = (0, 0, 0), segments: int = 24) -> Mesh:
    """UV sphere centred at ``center``."""
    phi = np.linspace(-np.pi / 2, np.pi / 2, segments // 2 + 1)
    mesh = lathe(radius * np.cos(phi), radius * np.sin(phi), segments=segments, caps=False)
    return transformed(mesh, translation=center)


def _frames(path: FloatArray, closed: bool) -> tuple[FloatArray, FloatArray]:
    """Normal and binormal along a path by parallel transport of the first normal."""
    if closed:
        tangents = np.roll(path, -1, axis=0) - np.roll(path, 1, axis=0)
    else:
        tangents = np.gradient(path, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True) + 1e-12
    helper = np.array([0.0, 0.0, 1.0]) if abs(tangents[0, 2]) < 0.9 else np.array([1.0, 0, 0])
    normal = np.cross(tangents[0], helper)
    normals = np.empty_like(path)
    for k, tangent in enumerate(tangents):
        normal = normal - normal.dot(tangent) * tangent
        normal /= np.linalg.norm(normal) + 1e-12
        normals[k] = normal
    return normals, np.cross(tangents, normals)


def tube(
    path: ArrayLike,
    radius: float | ArrayLike,
    *,
    segments: int = 12,
    closed: bool = False,
    caps: bool = True,
) -> Mesh:
    """Tube of circular cross-section swept along a polyline.

    Parameters
    ----------
    path : (N, 3) float
        Centre line, N >= 2.
    radius : float or (N,) float
        Tube radius at every path point.
    closed : bool
        The path is a loop (its last point joins its first).
    caps : bool
        Close the two ends of an open tube.
    """
    path = np.asarray(path, dtype=np.float64)
    radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(path),)).copy()
    normals, binormals = _frames(path, closed)
    if caps and not closed:
        path = np.concatenate([path[:1], path, path[-1:]])
        radii = np.concatenate([[0.0], radii, [0.0]])
        normals = np.concatenate([normals[:1], normals, normals[-1:]])
        binormals = np.concatenate([binormals[:1], binormals, binormals[-1:]])
    theta = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    offsets = (
        np.cos(theta)[None, :, None] * normals[:, None, :]
        + np.sin(theta)[None, :, None] * binormals[:, None, :]
    )
    grid = path[:, None, :] + radii[:, None, None] * offsets
    return grid_surface(grid, wrap_rows=closed, wrap_cols=True)


def rod(start: ArrayLike, end: ArrayLike, radius: float, *, segments: int = 12) -> Mesh:
    """Capped cylinder between two points."""
    return tube(
        np.stack([np.asarray(start, float), np.asarray(end, float)]), radius, segments=segments
    )


def triangulate_polygon(polygon: ArrayLike) -> NDArray[np.int64]:
    """Ear-clipping triangulation of a simple polygon.

    Parameters
    ----------
    polygon : (M, 2) float
        Vertices in order, either orientation, no holes.

    Returns
    -------
    (M - 2, 3) int64 indices into ``polygon``.
    """
    points = np.asarray(polygon, dtype=np.float64)
    x, y = points[:, 0], points[:, 1]
    ccw = np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    remaining = list(range(len(points))) if ccw else list(range(len(points)))[::-1]
    triangles: list[tuple[int, int, int]] = []

    def cross(o: int, a: int, b: int) -> float:
        return float(
            (points[a, 0] - points[o, 0]) * (points[b, 1] - points[o, 1])
            - (points[a, 1] - points[o, 1]) * (points[b, 0] - points[o, 0])
        )

    while len(remaining) > 3:
        for k in range(len(remaining)):
            p, q, r = remaining[k - 1], remaining[k], remaining[(k + 1) % len(remaining)]
            if cross(p, q, r) <= 1e-12:
                continue
            others = [m for m in remaining if m not in (p, q, r)]
            if any(
                cross(p, q, m) >= 0 and cross(q, r, m) >= 0 and cross(r, p, m) >= 0 for m in others
            ):
                continue
            triangles.append((p, q, r))
            remaining.pop(k)
            break
        else:  # numerically degenerate remainder: fan it rather than loop forever
            triangles.extend(
                (remaining[0], remaining[m], remaining[m + 1]) for m in range(1, len(remaining) - 1)
            )
            remaining = remaining[:3]
            break
    triangles.append(tuple(remaining))  # type: ignore[arg-type]
    return np.asarray(triangles, dtype=np.int64)


def extrude(polygon: ArrayLike, height: float, *, z0: float = 0.0) -> Mesh:
    """Prism of a simple 2D polygon (M, 2) from ``z0`` to ``z0 + height`` along z."""
    outline = np.asarray(polygon, dtype=np.float64)
    m = len(outline)
    bottom = np.column_stack([outline, np.full(m, z0)])
    top = np.column_stack([outline, np.full(m, z0 + height)])
    side = grid_surface(np.stack([bottom, top]), wrap_cols=True)
    caps = triangulate_polygon(outline)
    cap_faces = np.concatenate([caps[:, ::-1], caps + m])
    return merge([side, Mesh(np.concatenate([bottom, top]), cap_faces)])


def extrude_annulus(outer: ArrayLike, inner: ArrayLike, height: float, *, z0: float = 0.0) -> Mesh:
    """Prism of the region between two loops of equal vertex count M (e.g. a gear with a bore)."""
    loops = [np.asarray(loop, dtype=np.float64) for loop in (outer, inner)]
    rings = [
        np.column_stack([loop, np.full(len(loop), z)]) for z in (z0, z0 + height) for loop in loops
    ]
    bottom_outer, bottom_inner, top_outer, top_inner = rings
    order: Sequence[FloatArray] = [bottom_inner, bottom_outer, top_outer, top_inner]
    return grid_surface(np.stack(order), wrap_rows=True, wrap_cols=True)
