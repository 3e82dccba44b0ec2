"""k nearest neighbours of every point, the point itself first, in distance order."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def knn_indices(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of the k nearest points of each point, itself first, ascending distance.

    Parameters
    ----------
    points : (n, 3) float32, any unit.
    k : neighbourhood size including the point itself (k <= n).

    Returns
    -------
    (n, k) int64.
    """
    n = points.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"k must lie in [1, {n}], got {k}.")
    _, idx = cKDTree(points).query(points, k=k)
    idx = np.asarray(idx, dtype=np.int64).reshape(n, k)
    own = np.arange(n)
    # Duplicate points tie at distance 0 with the point itself; the convention wants it first.
    rows = np.flatnonzero(idx[:, 0] != own)
    for r in rows:
        others = idx[r][idx[r] != r][: k - 1]
        idx[r] = np.concatenate(([r], others))
    return idx


def knn_batch(points: np.ndarray, k: int) -> np.ndarray:
    """knn_indices for a batch: (B, n, 3) float32 -> (B, n, k) int64."""
    return np.stack([knn_indices(p, k) for p in points])
