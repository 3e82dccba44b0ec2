"""Pose refinement: the hand-eye error that the views of one turn disagree about, corrected.

A hand-eye calibration that is off by a centimetre and a degree or two places every view of
the turn a little wrong in the gripper frame, and differently for each wrist angle (the same
world error, seen from a gripper that has turned), so the fused cloud smears. At 1.8 m a 4°
error moves the garment by 12 cm, much more than ICP per view can follow, but between two
views 10° apart the difference is a centimetre or two. So the views are registered to each
other, not one by one to a model: one correction F of the camera pose, the same for every
view (T_world_camera_i -> T_world_camera_i @ F, a fixed camera's extrinsics or an arm camera's
hand-eye transform), is fitted so that each view's points lie on the surfaces of the views
next to it in the turn, point to plane, by damped Gauss-Newton over F's six parameters, with
the correspondences' reach narrowing from `max_distance_m[0]` to `max_distance_m[-1]`:

- the wrist angles are the robot's, exact to its encoders: no view is turned about the wrist
  axis on its own, only the common F moves every view, and what F cannot change (a shift along
  or a turn about the wrist axis of the whole cloud) changes no class either;
- the correction is refused, and the reported poses kept, when it does not converge (the last
  step still moving more than `converged_m`), when it leaves the bounds (`max_translation_m`,
  `max_rotation_deg`), or when it does not bring the views closer together (the residual at F
  against the reported poses', on the same narrowest reach); the answer says which.

Normals are estimated once per view by open3d; the rest is numpy, seeded and exact, so the
correction, and the cloud, are the same bits on every run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from service.pipeline.segment import Crop


@dataclass(frozen=True)
class RefineSettings:
    """The fit and its bounds; lengths in metres, angles in degrees."""

    voxel_m: float = 0.012
    max_points_per_view: int = 150
    pair_offsets: tuple[int, ...] = (1, 3, 9)
    max_distance_m: tuple[float, ...] = (0.06,) * 3 + (0.04,) * 3 + (0.025,) * 3 + (0.015,) * 3
    max_normal_angle_deg: float = 35.0
    normal_neighbours: int = 10
    min_points: int = 30
    damping: float = 1e-3
    converged_m: float = 0.005
    min_gain: float = 0.01
    max_translation_m: float = 0.05
    max_rotation_deg: float = 8.0
    seed: int = 0


@dataclass
class RefineReport:
    """What refinement did: the correction (or why the reported poses were kept)."""

    applied: bool = False
    reason: str = "not run"
    translation_m: float = 0.0
    rotation_deg: float = 0.0
    residual_before_m: float = 0.0
    residual_after_m: float = 0.0
    views: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "applied": self.applied,
            "reason": self.reason,
            "translation_m": round(self.translation_m, 5),
            "rotation_deg": round(self.rotation_deg, 4),
            "residual_before_m": round(self.residual_before_m, 5),
            "residual_after_m": round(self.residual_after_m, 5),
            "views": self.views,
        }


@dataclass(frozen=True)
class _View:
    index: int
    p_cam: np.ndarray  # (K, 3) float64, camera frame
    n_cam: np.ndarray  # (K, 3) float64 unit normals, camera frame
    tree: cKDTree  # of p_cam: distances do not change when F moves the views


def _views(crops: list[Crop | None], T_world_camera: np.ndarray, s: RefineSettings) -> list[_View]:
    """Each view's points thinned to one per `voxel_m` voxel, at most `max_points_per_view`
    of them drawn (seeded), with normals from their `normal_neighbours` nearest thinned points
    (the smallest principal axis)."""
    rng = np.random.default_rng(s.seed)
    out = []
    for i, crop in enumerate(crops):
        if crop is None or len(crop.points_m) < s.min_points:
            continue
        T_cw = np.linalg.inv(T_world_camera[i])
        world = crop.points_m.astype(np.float64) + crop.origin_m
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(world @ T_cw[:3, :3].T
                                                                + T_cw[:3, 3]))  # fmt: skip
        thinned = np.asarray(pc.voxel_down_sample(s.voxel_m).points)
        if len(thinned) < s.min_points:
            continue
        p = thinned
        if len(p) > s.max_points_per_view:
            p = p[np.sort(rng.choice(len(p), s.max_points_per_view, replace=False))]
        _, near = cKDTree(thinned).query(p, k=s.normal_neighbours)
        patch = thinned[near] - thinned[near].mean(1, keepdims=True)
        _, vectors = np.linalg.eigh(np.einsum("kni,knj->kij", patch, patch))
        tree = cKDTree(p)
        out.append(_View(i, p, vectors[:, :, 0], tree))
    return out


def _pairs(views: list[_View], s: RefineSettings) -> list[tuple[int, int]]:
    """Each view with the views `pair_offsets` later in the turn (wrapping round)."""
    m = len(views)
    return sorted({(a, (a + k) % m) for a in range(m) for k in s.pair_offsets if k % m})


def _system(
    views: list[_View], pairs: list[tuple[int, int]], T_G_camera: np.ndarray, F: np.ndarray,
    distance_m: float, s_cos: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, float, int]:  # fmt: skip
    """Normal equations (6x6, 6) of the point-to-plane residuals within `distance_m` at F,
    the truncated cost (the mean of min(r^2, distance^2) over every point, one without a
    neighbour within reach counting distance^2), and the number of residuals."""
    T = np.stack([T_G_camera[v.index] for v in views]) @ F
    R = T[:, :3, :3]
    sizes = np.array([len(v.p_cam) for v in views])
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    owner = np.repeat(np.arange(len(views)), sizes)
    p_cam = np.concatenate([v.p_cam for v in views])
    p_G = np.einsum("kij,kj->ki", R[owner], p_cam) + T[owner, :3, 3]
    n_G = np.einsum("kij,kj->ki", R[owner], np.concatenate([v.n_cam for v in views]))
    sources: dict[int, list[int]] = {}
    for a, b in pairs:
        sources.setdefault(b, []).append(a)
    fa_parts, fb_parts = [], []
    total, outliers = 0, 0
    for b, those in sources.items():
        flat = np.concatenate([start[a] + np.arange(sizes[a]) for a in those])
        # Into b's camera frame, where its tree was built (rigid: the same distances).
        T_b_G = np.linalg.inv(T[b])
        d, j = views[b].tree.query(p_G[flat] @ T_b_G[:3, :3].T + T_b_G[:3, 3],
                                   distance_upper_bound=distance_m)  # fmt: skip
        ok = np.isfinite(d)
        jj = np.where(ok, j, 0)
        # A neighbour on a surface facing another way (the garment's other layer) is none.
        ok &= np.abs(np.einsum("ij,ij->i", n_G[flat], n_G[start[b] + jj])) >= s_cos
        total += len(flat)
        outliers += int((~ok).sum())
        fa_parts.append(flat[ok])
        fb_parts.append(start[b] + j[ok])
    fa, fb = np.concatenate(fa_parts), np.concatenate(fb_parts)
    normal = n_G[fb]
    r = np.einsum("ij,ij->i", normal, p_G[fa] - p_G[fb])
    # r moves with F @ exp(omega, v) as n . R (omega x p + v) for each side's camera point p:
    # d r / d omega = p x (R^T n), d r / d v = R^T n.
    a_side = np.einsum("kji,kj->ki", R[owner[fa]], normal)
    b_side = np.einsum("kji,kj->ki", R[owner[fb]], normal)
    J = np.concatenate(
        [np.cross(p_cam[fa], a_side) - np.cross(p_cam[fb], b_side), a_side - b_side], 1
    )
    cost = (float(np.minimum(r * r, distance_m**2).sum()) + outliers * distance_m**2) / max(
        total, 1
    )
    return J.T @ J, J.T @ r, cost, len(r)


def _exp(xi: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(xi[:3]).as_matrix()
    T[:3, 3] = xi[3:]
    return T


def _log(T: np.ndarray) -> np.ndarray:
    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]])


def refine_poses(
    crops: list[Crop | None],
    T_world_camera: np.ndarray,
    T_G_camera: np.ndarray,
    settings: RefineSettings | None = None,
    report: RefineReport | None = None,
) -> np.ndarray:
    """The camera poses in G with one common correction F fitted (see the module).

    Parameters
    ----------
    crops : N segmented crops (support planes already cut), None where a frame has none.
    T_world_camera : (N, 4, 4) float64, reported.
    T_G_camera : (N, 4, 4) float64, reported, in the gravity-aligned gripper frame.

    Returns
    -------
    (N, 4, 4) float64: T_G_camera @ F, or T_G_camera itself when the correction is refused.
    """
    s = settings or RefineSettings()
    report = report if report is not None else RefineReport()
    views = _views(crops, T_world_camera, s)
    report.views = len(views)
    if len(views) < 3:
        report.reason = f"{len(views)} views hold points; at least 3 are needed"
        return T_G_camera
    pairs = _pairs(views, s)
    cos_max = (
        float(np.cos(np.radians(s.max_normal_angle_deg))) if s.max_normal_angle_deg < 90 else 0.0
    )
    F = np.eye(4)
    step_m = float("inf")
    for distance in s.max_distance_m:
        H, g, _, count = _system(views, pairs, T_G_camera, F, distance, cos_max)
        if count < 6:
            break
        # A weak prior pulls F towards the reported poses along what the views cannot see
        # (a shift along, a turn about the wrist axis), so that F does not wander there.
        prior = s.damping * np.trace(H) / 6.0
        xi = -np.linalg.solve(H + prior * np.eye(6), g + prior * _log(F))
        F = F @ _exp(xi)
        step_m = float(np.linalg.norm(xi[3:]) + np.linalg.norm(xi[:3]))  # 1 rad ~ 1 m
    final = s.max_distance_m[-1]
    _, _, before, _ = _system(views, pairs, T_G_camera, np.eye(4), final, cos_max)
    _, _, after, _ = _system(views, pairs, T_G_camera, F, final, cos_max)
    before, after = float(np.sqrt(before)), float(np.sqrt(after))
    moved = float(np.linalg.norm(F[:3, 3]))
    turned = float(np.degrees(np.linalg.norm(Rotation.from_matrix(F[:3, :3]).as_rotvec())))
    report.translation_m, report.rotation_deg = moved, turned
    report.residual_before_m, report.residual_after_m = before, after
    if step_m > s.converged_m:
        report.reason = f"did not converge (last step {step_m * 1000:.1f} mm)"
    elif moved > s.max_translation_m:
        report.reason = f"translation {moved * 100:.1f} cm over {s.max_translation_m * 100:g} cm"
    elif turned > s.max_rotation_deg:
        report.reason = f"rotation {turned:.1f} deg over {s.max_rotation_deg:g} deg"
    elif not after < (1.0 - s.min_gain) * before:
        report.reason = (
            f"the views did not come closer ({after * 1000:.2f} mm against {before * 1000:.2f})"
        )
    else:
        report.applied, report.reason = True, "applied"
        return np.asarray(T_G_camera @ F)
    return T_G_camera
