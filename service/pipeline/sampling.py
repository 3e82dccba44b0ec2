"""Seeded sampling of a fixed-size cloud, normalised to zero mean and the unit ball."""

from __future__ import annotations

import numpy as np

from service.errors import EmptyPointCloud


def normalise_unit_ball(points: np.ndarray) -> np.ndarray:
    """Shift to zero mean and scale so the farthest point lies on the unit sphere.

    Parameters
    ----------
    points : (n, 3) float, any unit.

    Returns
    -------
    (n, 3) float32, unitless.
    """
    points = np.asarray(points, dtype=np.float64)
    mean = points.mean(axis=0, keepdims=True)
    centred = points - mean
    radius = float(np.sqrt((centred**2).sum(axis=1).max()))
    # Rounding leaves a residue when every point is the same; scale the test to the coordinates.
    if not np.isfinite(radius) or radius <= 1e-9 * max(1.0, float(np.abs(mean).max())):
        raise EmptyPointCloud("the cloud has no extent: every point is at the same place.")
    return (centred / radius).astype(np.float32)


def sample_cloud(points: np.ndarray, n_points: int, rng: np.random.Generator) -> np.ndarray:
    """Pick `n_points` points at random (without replacement where possible) and normalise.

    Parameters
    ----------
    points : (M, 3) float, metres, any frame.
    n_points : points to keep.
    rng : the Generator that makes the choice.

    Returns
    -------
    (n_points, 3) float32, zero mean, inside the unit ball.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
        raise EmptyPointCloud(f"expected a non-empty (M, 3) cloud, got shape {points.shape}.")
    m = points.shape[0]
    idx = rng.choice(m, size=n_points, replace=m < n_points)
    return normalise_unit_ball(points[idx])
