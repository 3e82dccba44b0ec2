"""Support planes: a floor, table top or wall that reaches into the region is found and cut away.

The region below the gripper is a cylinder; a camera mounted high, a garment held low or a cell
with a wall close by puts the floor, a table or the wall inside it, and fusion would take them
for cloth. Between segmentation and fusion, the segmented points of a few frames (world axes,
z up) are searched for:

- horizontal planes (floor, table top): a peak of the height histogram that holds a large share
  of the points and spreads wide in both horizontal directions, which hanging cloth never does;
- vertical planes (walls, a table's side): a 2-point RANSAC line in the horizontal plane, far
  from the wrist axis (a hanging garment's own flat parts pass near the axis, below its grasp).

Every pixel within `margin_m` (or the plane's measured noise band, if wider) of a found plane,
on it or behind it (below the floor, beyond the wall) is dropped from its crop. A client that
knows its floor sends `floor_z_m`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from service.pipeline.segment import Crop


@dataclass(frozen=True)
class SupportSettings:
    """How support planes are searched for; lengths in metres, shares of the pooled points."""

    enabled: bool = True
    frames: int = 6
    max_points: int = 20000
    bin_m: float = 0.01
    min_share: float = 0.08
    peak_over_median: float = 4.0
    min_extent_m: float = 0.25
    wall_min_axis_distance_m: float = 0.15
    wall_min_height_m: float = 0.3
    wall_min_width_m: float = 0.15  # a table's side where it grazes the region is this narrow
    inlier_m: float = 0.025
    margin_m: float = 0.02
    thickness_sigmas: float = 3.0
    ransac_iterations: int = 200
    seed: int = 0


@dataclass(frozen=True)
class Plane:
    """The plane normal . p = offset (world frame, metres); normal points to the garment's side."""

    normal: tuple[float, float, float]
    offset: float
    kind: str  # "floor" (nothing below it is kept), "horizontal" or "vertical"
    thickness_m: float = 0.0  # the measured noise band about the plane, cut as well


def _thickness(residual_m: np.ndarray, s: SupportSettings) -> float:
    """`s.thickness_sigmas` robust standard deviations (MAD) of the inliers' distances."""
    mad = np.median(np.abs(residual_m - np.median(residual_m)))
    return float(s.thickness_sigmas * 1.4826 * mad)


def pooled_frames(n_present: int, s: SupportSettings) -> list[int]:
    """Which of `n_present` segmented crops (those that kept a pixel, in order) the search pools:
    up to `s.frames` evenly spaced."""
    if n_present == 0:
        return []
    picks = np.linspace(0, n_present - 1, min(s.frames, n_present)).astype(int)
    return [int(i) for i in np.unique(picks)]


def _pooled_points(pooled: list[Crop], s: SupportSettings) -> np.ndarray:
    """(P, 3) float64 world points of the pooled crops, at most max_points."""
    if not pooled:
        return np.zeros((0, 3))
    sizes = np.array([len(c.points_m) for c in pooled])
    total = int(sizes.sum())
    if total <= s.max_points:
        return np.concatenate([c.points_m + c.origin_m for c in pooled])
    # The points drawn are those of the whole pool; only they are moved to the world frame.
    rng = np.random.default_rng(s.seed)
    pick = np.sort(rng.choice(total, s.max_points, replace=False))
    ends = np.cumsum(sizes)
    crop_of = np.searchsorted(ends, pick, side="right")
    starts = ends - sizes
    parts = []
    for j in np.unique(crop_of):
        rows = pick[crop_of == j] - starts[j]
        parts.append(pooled[j].points_m[rows] + pooled[j].origin_m)
    return np.concatenate(parts)


def _spread(values: np.ndarray) -> float:
    lo, hi = np.percentile(values, [5, 95])
    return float(hi - lo)


def _horizontal_planes(points: np.ndarray, s: SupportSettings) -> list[Plane]:
    z = points[:, 2]
    edges = np.arange(z.min(), z.max() + 2 * s.bin_m, s.bin_m)
    counts, _ = np.histogram(z, edges)
    window = np.convolve(counts, np.ones(3), mode="same")
    busy = window[window > 0]
    floor = max(s.min_share * len(z), s.peak_over_median * float(np.median(busy)))
    planes: list[Plane] = []
    for _ in range(2):
        peak = int(np.argmax(window))
        if window[peak] < floor:
            break
        window[max(peak - 3, 0) : peak + 4] = 0
        centre = 0.5 * (edges[peak] + edges[peak + 1])
        slab = points[np.abs(z - centre) < 1.5 * s.bin_m]
        if _spread(slab[:, 0]) < s.min_extent_m or _spread(slab[:, 1]) < s.min_extent_m:
            continue
        height = float(np.median(slab[:, 2]))
        band = z[np.abs(z - height) < s.inlier_m] - height
        planes.append(Plane((0.0, 0.0, 1.0), height, "horizontal", _thickness(band, s)))
    if planes:
        lowest = min(planes, key=lambda p: p.offset)
        planes = [replace(p, kind="floor") if p is lowest else p for p in planes]
    return planes


def _vertical_planes(points: np.ndarray, axis_xy: np.ndarray, s: SupportSettings) -> list[Plane]:
    xy = points[:, :2] - axis_xy
    far = np.hypot(xy[:, 0], xy[:, 1]) > s.wall_min_axis_distance_m
    if far.sum() < s.min_share * len(points):
        return []
    cand_xy, cand_z = xy[far], points[far, 2]
    rng = np.random.default_rng(s.seed)
    pairs = rng.integers(0, len(cand_xy), (s.ransac_iterations, 2))
    direction = cand_xy[pairs[:, 1]] - cand_xy[pairs[:, 0]]
    length = np.hypot(direction[:, 0], direction[:, 1])
    ok = length > 0.05
    if not ok.any():
        return []
    normals = np.stack([-direction[ok, 1], direction[ok, 0]], axis=1) / length[ok, None]
    offsets = np.einsum("ij,ij->i", normals, cand_xy[pairs[ok, 0]])
    probe = cand_xy[rng.choice(len(cand_xy), min(2000, len(cand_xy)), replace=False)]
    support = (np.abs(probe @ normals.T - offsets) < s.inlier_m).sum(axis=0)
    best = int(np.argmax(support))
    normal, offset = normals[best], float(offsets[best])
    inliers = np.abs(cand_xy @ normal - offset) < s.inlier_m
    if inliers.sum() < s.min_share * len(points) or abs(offset) < s.wall_min_axis_distance_m:
        return []
    along = cand_xy[inliers] @ np.array([-normal[1], normal[0]])
    if _spread(cand_z[inliers]) < s.wall_min_height_m or _spread(along) < s.wall_min_width_m:
        return []
    if offset > 0:  # the axis (origin of xy) must lie on the positive side
        normal, offset = -normal, -offset
    world_offset = offset + float(normal @ axis_xy)
    residual = cand_xy[inliers] @ normal - offset
    return [Plane((float(normal[0]), float(normal[1]), 0.0), world_offset, "vertical",
                  _thickness(residual, s))]  # fmt: skip


def find_support_planes(
    crops: list[Crop | None], floor_z_m: float | None, settings: SupportSettings
) -> list[Plane]:
    """The floor, table tops and walls among the segmented points of a capture.

    Parameters
    ----------
    crops : the segmented frames (None where a frame kept nothing).
    floor_z_m : the floor's height in the world frame when the client knows it, else None.
    """
    present = [c for c in crops if c is not None]
    pooled = [present[i] for i in pooled_frames(len(present), settings)]
    origins_xy = np.array([c.origin_m[:2] for c in present]).reshape(-1, 2)
    return search_support_planes(pooled, origins_xy, floor_z_m, settings)


def search_support_planes(
    pooled: list[Crop], origins_xy: np.ndarray, floor_z_m: float | None, settings: SupportSettings
) -> list[Plane]:
    """`find_support_planes` given its inputs: the crops it pools (`pooled_frames` of those that
    kept a pixel) and the (n, 2) float64 gripper positions of every crop that kept a pixel,
    whose mean is the wrist axis."""
    planes = [] if floor_z_m is None else [Plane((0.0, 0.0, 1.0), float(floor_z_m), "floor")]
    if not settings.enabled:
        return planes
    points = _pooled_points(pooled, settings)
    if len(points) < 100:
        return planes
    found = _horizontal_planes(points, settings)
    if floor_z_m is not None:
        found = [replace(p, kind="horizontal") for p in found]
    axis_xy = np.mean(origins_xy, axis=0)
    return planes + found + _vertical_planes(points, axis_xy, settings)


def plane_rows(planes: list[Plane], origin_m: np.ndarray, margin_m: float) -> np.ndarray:
    """The planes about a frame's gripper, as `segment.PlaneCut` gives them: (P, 6) float32
    rows (n_x, n_y, n_z, shift, band, horizontal); a point at (dx, dy, dz) from `origin_m` has
    the height (n_x * dx + n_y * dy) + (n_z * dz + shift) above the plane, and the band is
    margin_m or the plane's noise band, whichever is wider."""
    rows = np.zeros((len(planes), 6), dtype=np.float32)
    for j, plane in enumerate(planes):
        n = np.asarray(plane.normal, dtype=np.float64)
        rows[j, :3] = n
        rows[j, 3] = float(n @ origin_m) - plane.offset
        rows[j, 4] = max(margin_m, plane.thickness_m)
        rows[j, 5] = plane.kind == "horizontal"
    return rows


def off_support(
    dx: np.ndarray,
    dy: np.ndarray,
    dz: np.ndarray,
    origin_m: np.ndarray,
    planes: list[Plane],
    margin_m: float,
) -> np.ndarray:
    """Which points lie off every plane: farther than margin_m (or the plane's noise band) from
    it, and on the garment's side of a floor or a wall.

    dx, dy, dz : float32 arrays of one shape, metres, world axes, relative to `origin_m` (the
    gripper, (3,) float64 world). The heights are float32 sums in a fixed order
    (`plane_rows`), the same bits as segmentation's compiled pass computes for each pixel
    (`segment.segment_frame_tested`).
    """
    keep = np.ones(np.shape(dx), dtype=bool)
    for n_x, n_y, n_z, shift, band, horizontal in plane_rows(planes, origin_m, margin_m):
        height = (n_x * dx + n_y * dy) + (n_z * dz + shift)
        keep &= (np.abs(height) if horizontal else height) > band
    return keep


def cut_support(crop: Crop | None, planes: list[Plane], margin_m: float) -> Crop | None:
    """The crop without the pixels on (within margin_m) or behind any of the planes."""
    if crop is None or not planes:
        return crop
    p = crop.points_m
    keep = off_support(p[:, 0], p[:, 1], p[:, 2], crop.origin_m, planes, margin_m)
    if keep.all():
        return crop
    if not keep.any():
        return None
    return replace(crop, values_m=crop.values_m[keep], n_valid=int(keep.sum()),
                   rows=crop.rows[keep], cols=crop.cols[keep],
                   points_m=crop.points_m[keep])  # fmt: skip
