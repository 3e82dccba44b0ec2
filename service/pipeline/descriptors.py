"""Hand-made descriptors of a fused cloud, appended to the encoder's feature where a bundle asks.

The encoder sees a cloud scaled to the unit ball, so it cannot tell a child's T-shirt from an
XXL one, nor shorts from pants of the same cut; `size` gives the classifier the garment's
extent in metres. `fpfh` pools Fast Point Feature Histograms (local surface shape, Rusu et al.
2009) over the cloud. Both are computed on `descriptor_points`, a seeded random subset of
`DESCRIPTOR_POINTS` points, so that a stored training cloud of that many points and a full
fused cloud at serving time are described alike (FPFH depends on point density).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from service.open3d_lean import o3d
from service.pipeline.fpfh import fpfh_histograms
from service.pipeline.normals import estimate_normals

DESCRIPTOR_POINTS = 2048
SIZE_BANDS = 8
DESCRIPTORS = ("size", "fpfh")


@dataclass(frozen=True)
class FpfhSettings:
    """Downsampling and the two search radii of FPFH, metres (garments are about 1 m long)."""

    voxel_size_m: float = 0.02
    normal_radius_m: float = 0.05
    feature_radius_m: float = 0.10
    max_neighbours: int = 50


def descriptor_points(points_m: np.ndarray, seed: int = 0) -> np.ndarray:
    """A seeded random subset of `DESCRIPTOR_POINTS` points (all of them when there are fewer).

    Parameters
    ----------
    points_m : (M, 3) float, metres, gravity-aligned gripper frame.

    Returns
    -------
    (min(M, DESCRIPTOR_POINTS), 3) float64, metres, same frame.
    """
    points_m = np.asarray(points_m, dtype=np.float64)
    if len(points_m) <= DESCRIPTOR_POINTS:
        return points_m
    pick = np.random.default_rng(seed).choice(len(points_m), DESCRIPTOR_POINTS, replace=False)
    return points_m[np.sort(pick)]


def size_descriptor(points_m: np.ndarray) -> np.ndarray:
    """The garment's extent in metres, robust to stray points (1st to 99th percentiles).

    Parameters
    ----------
    points_m : (M, 3) float, metres, gravity-aligned gripper frame (z up, gripper at 0).

    Returns
    -------
    (7 + SIZE_BANDS,) float32: height, depth below the gripper, the two horizontal and the three
    principal standard deviations, and the 90th-percentile distance from the vertical axis
    through the cloud's horizontal median in `SIZE_BANDS` equal height bands, top first.
    """
    p = np.asarray(points_m, dtype=np.float64)
    z = p[:, 2]
    lo, hi = np.percentile(z, [1.0, 99.0])
    xy = p[:, :2] - np.median(p[:, :2], axis=0)
    horizontal = np.sqrt(np.maximum(np.linalg.eigvalsh(np.cov(xy.T)), 0.0))
    principal = np.sqrt(np.maximum(np.linalg.eigvalsh(np.cov((p - p.mean(0)).T)), 0.0))
    radius = np.linalg.norm(xy, axis=1)
    edges = np.linspace(hi, lo, SIZE_BANDS + 1)
    bands = []
    for top, bottom in zip(edges[:-1], edges[1:], strict=True):
        inside = (z <= top) & (z >= bottom)
        bands.append(float(np.percentile(radius[inside], 90.0)) if inside.sum() > 5 else 0.0)
    return np.array([hi - lo, -lo, *horizontal, *principal, *bands], dtype=np.float32)


def oriented_points(
    points_m: np.ndarray,
    settings: FpfhSettings = FpfhSettings(),
    map_parts: Callable[..., Iterable[Any]] = map,
) -> tuple[np.ndarray, np.ndarray]:
    """The points FPFH is computed on and their normals: the cloud downsampled on a voxel grid
    by open3d, normals estimated as open3d's `estimate_normals` does (`normals.estimate_normals`,
    compiled, bit for bit; its halves by `map_parts`) and turned away from the wrist axis.

    Returns
    -------
    (P, 3) float64 points, metres, and (P, 3) float64 unit normals.
    """
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_m.astype(np.float64)))
    points = np.asarray(cloud.voxel_down_sample(settings.voxel_size_m).points).copy()
    normals = estimate_normals(points, settings.normal_radius_m, settings.max_neighbours,
                               map_parts)  # fmt: skip
    # Normals of a hanging garment have no inside; orient them away from the wrist axis so
    # that the histograms do not depend on the arbitrary sign open3d picks.
    outward = points * np.array([1.0, 1.0, 0.0])
    flip = np.einsum("ij,ij->i", normals, outward) < 0
    normals[flip] *= -1.0
    return points, normals


def fpfh_descriptor(
    points_m: np.ndarray,
    settings: FpfhSettings = FpfhSettings(),
    map_parts: Callable[..., Iterable[None]] = map,
) -> np.ndarray:
    """Mean and standard deviation over points of the 33-bin FPFH histograms of
    `oriented_points`.

    Parameters
    ----------
    points_m : (M, 3) float, metres, gravity-aligned gripper frame.
    map_parts : how `fpfh.fpfh_histograms` runs its halves (`map` in turn, a pool's side by
        side); the same bits either way.

    Returns
    -------
    (66,) float32.
    """
    points, normals = oriented_points(points_m, settings, map_parts)
    # open3d's compute_fpfh_feature with a hybrid search, bit for bit, compiled (fpfh.py)
    histograms = fpfh_histograms(  # (points, 33), each 11-bin third sums to 200
        points, normals, settings.feature_radius_m, 2 * settings.max_neighbours, map_parts
    )
    return np.concatenate([histograms.mean(0), histograms.std(0)]).astype(np.float32)


def describe(
    points_m: np.ndarray,
    names: tuple[str, ...],
    seed: int = 0,
    map_parts: Callable[..., Iterable[None]] = map,
) -> np.ndarray:
    """The named descriptors of a fused cloud, concatenated in the order given.

    Parameters
    ----------
    points_m : (M, 3) float, metres, gravity-aligned gripper frame.
    names : a sequence of `DESCRIPTORS`.
    map_parts : passed to `fpfh_descriptor`.

    Returns
    -------
    (D,) float32; (0,) when `names` is empty.
    """
    unknown = [n for n in names if n not in DESCRIPTORS]
    if unknown:
        raise ValueError(f"unknown descriptors {unknown}; known: {list(DESCRIPTORS)}")
    if not names:
        return np.zeros(0, dtype=np.float32)
    subset = descriptor_points(points_m, seed)
    parts: dict[str, Callable[[np.ndarray], np.ndarray]] = {
        "size": size_descriptor,
        "fpfh": lambda p: fpfh_descriptor(p, map_parts=map_parts),
    }
    return np.concatenate([parts[n](subset) for n in names]).astype(np.float32)
