"""Area-uniform surface sampling of a mesh.

Normalisation into the unit ball is the pipeline's own step,
:func:`service.pipeline.sampling.normalise_unit_ball`, so corpus and service clouds match exactly.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from model_export.corpus.meshes import Mesh


def triangle_areas(mesh: Mesh) -> NDArray[np.float64]:
    """(F,) float64 area of every face, model units squared."""
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def sample_surface(mesh: Mesh, n_points: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """Draw points uniformly by area on the surface of a mesh.

    Faces are chosen with probability proportional to their area, then a point is drawn
    uniformly inside each chosen triangle (square-root barycentric mapping).

    Parameters
    ----------
    mesh : Mesh
        Any triangle soup with a positive total area.
    n_points : int
        Number of points to draw.
    rng : numpy.random.Generator
        The only source of randomness.

    Returns
    -------
    (n_points, 3) float64, model units, the mesh's frame.
    """
    areas = triangle_areas(mesh)
    total = areas.sum()
    if not np.isfinite(total) or total <= 0.0:
        raise ValueError("the mesh has no surface area to sample")
    face = rng.choice(len(areas), size=n_points, p=areas / total)
    r1, r2 = rng.random(n_points), rng.random(n_points)
    s = np.sqrt(r1)
    weights = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
    corners = mesh.vertices[mesh.faces[face]]  # (n, 3 corners, 3)
    return np.einsum("nk,nkd->nd", weights, corners)
