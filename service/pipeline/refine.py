"""Pose refinement: the hand-eye error that the views of one turn disagree about, corrected.

A hand-eye calibration that is off by a centimetre and a degree or two places every view of
the turn a little wrong in the gripper frame, and differently for each wrist angle (the same
world error, seen from a gripper that has turned), so the fused cloud smears. At 1.8 m a 4°
error moves the garment by 12 cm, much more than ICP per view can follow, but between two
views 10° apart the difference is a centimetre or two. So the views are registered to each
other, not one by one to a model: one correction F of the camera pose, the same for every
view (T_world_camera_i -> T_world_camera_i @ F, a fixed camera's extrinsics or an arm camera's
hand-eye transform), is fitted so that each view's points lie on the surfaces of the views
`pair_offsets` further on in the turn, point to plane, by damped Gauss-Newton over F's six
parameters, with the correspondences' reach narrowing from `max_distance_m[0]` to
`max_distance_m[-1]` and the pairs further apart in the turn joining the fit only once the
reach has narrowed to their `pair_reach_m` (before, views 90° apart differ by more than the
reach, and their matches are wrong ones); a match whose normals differ by more than
`max_normal_angle_deg` (the garment's other layer) is no match:

- the wrist angles are the robot's, exact to its encoders: no view is turned about the wrist
  axis on its own, only the common F moves every view, and what F cannot change (a shift along
  or a turn about the wrist axis of the whole cloud) changes no class either;
- the correction is refused, and the reported poses kept, when it does not converge (the last
  step still moving more than `converged_m`, after up to `max_extra_steps` more at the
  narrowest reach), when it leaves the bounds (`max_translation_m`,
  `max_rotation_deg`), or, when `min_gain` is set, when it does not bring the views closer
  together by that share (the truncated residual at F against the reported poses', on the
  narrowest reach); the answer says which;
- then each view's own swing about the grasp point (the garment is not rigid in the gripper:
  it swings a little between views) is fitted, two horizontal-axis angles a view, jointly,
  the views' mean held at zero and the turn about the wrist axis left as reported; a view
  that would swing past `max_swing_deg` keeps its pose, and the whole swing is refused when
  it brings the views closer by less than `swing_min_gain` (its 72 angles fit the sensor's
  noise by up to 0.5 %; a real 3° swing gains 7-17 %);
- with F applied, the one-shot routes segment the capture again at the corrected poses
  (`resegment`, in `flow.fuse_capture`): the region below the gripper and the support planes
  had been placed with the reported ones.

Each view is thinned by drawing its raw points at random and putting each on the plane of its
nearest drawn neighbours; F is fitted from every `fit_source_stride`-th view's sources, each
matched against all the views `pair_offsets` on. A voxel grid instead (the same grid in every
view's camera frame), with F from every view, left a third more smear under the sensor's
noise (reports/refine_selection.md: at 1 cm / 2° 4.1 against 2.6 mm, at 2 cm / 4° 4.9
against 3.9). Draws, normals, matches and the fit are numpy and scipy, seeded and exact, the
views' planes and each target view's matches on the request's pool (`map_parts`), so the
correction, and the cloud, are the same bits on every run and with any thread count.
Measured in `reports/capture_faults.md` (`model_export.evaluation.capture_faults`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from service.open3d_lean import o3d
from service.pipeline.segment import Crop


@dataclass(frozen=True)
class RefineSettings:
    """The fit and its bounds; lengths in metres, angles in degrees."""

    # How each view is thinned. "random" (chosen, reports/refine_selection.md): raw_points
    # of its points drawn at random, max_target_points of them the targets and
    # max_points_per_view of those the sources, each put on the plane of its
    # normal_neighbours nearest drawn points. "voxel" (before): one point per voxel_m voxel,
    # max_points_per_view of them drawn, sources and targets alike, normals from their
    # normal_neighbours nearest voxel points; its grid is fixed in the camera frame, and
    # under the sensor's noise the views' residual smear was a third larger.
    thinning: str = "random"
    raw_points: int = 4000
    max_target_points: int = 600
    voxel_m: float = 0.012
    max_points_per_view: int = 150
    pair_offsets: tuple[int, ...] = (1, 3, 9)
    # Each offset's pairs join the fit once the reach is at most this: while F is still far
    # off, views far apart in the turn differ by more than the reach, and their matches are
    # wrong ones (at 2 cm / 4 deg, 17 % of corrections were refused for that).
    pair_reach_m: tuple[float, ...] = (float("inf"), 0.04, 0.025)
    max_distance_m: tuple[float, ...] = (0.06,) * 3 + (0.04,) * 3 + (0.025,) * 4
    # The common F is fitted from the points of every fit_source_stride-th view (each still
    # matched to the views pair_offsets on, all of them): F is one transform for every view.
    # Every 2nd view's leave as little smear as every view's (reports/refine_selection.md:
    # 2.6 against 2.7 mm at 1 cm / 2 deg, 3.9 and 3.9 at 2 cm / 4 deg), at 4/5 of the cost.
    # The swing stage uses every view.
    fit_source_stride: int = 2
    max_normal_angle_deg: float = 35.0
    normal_neighbours: int = 30
    min_points: int = 30
    damping: float = 1e-3
    converged_m: float = 0.005
    # Steps at the narrowest reach after the schedule while the last one still moved more
    # than converged_m (none when it has converged: those fits are as before). Some fits still
    # step 0.3-0.6 deg at the schedule's end, and settle two to four steps later.
    max_extra_steps: int = 6
    # Refuse a correction that brings the views closer by less than this share (None: no such
    # check). It leaves a capture that needs no correction as it was; on the product's own
    # designs, at exact poses and the three diagonal errors, it does from 1.3 points worse to
    # 5.3 better than none (reports/capture_faults.md).
    min_gain: float | None = 0.002
    max_translation_m: float = 0.05
    max_rotation_deg: float = 8.0
    # The second stage: each view's own swing about the grasp point, after F.
    swing: bool = True
    swing_distance_m: tuple[float, ...] = (0.03, 0.02, 0.015, 0.01)
    max_swing_deg: float = 5.0
    # The swing's own check (None: none): it fits two angles a view, so on exact poses it
    # brings the views closer by fitting noise (at most 0.5 % on ten own-design captures),
    # where a 3 deg swing gives 7-17 %.
    swing_min_gain: float | None = 0.02
    # With F applied, segment the capture again at the corrected poses (`flow.fuse_capture`):
    # the region below the gripper and the support planes were placed with the reported ones,
    # which at 2 cm / 4 deg clip a third to a half of some garments. The one-shot routes only:
    # a session keeps each frame's crop, not its depth.
    resegment: bool = True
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
    swing_views: int = 0
    swing_mean_deg: float = 0.0
    resegmented: bool = False
    # F (4, 4), camera frame: T_world_camera_i @ F are the corrected poses (identity if refused).
    correction: np.ndarray = field(default_factory=lambda: np.eye(4))

    def to_dict(self) -> dict[str, Any]:
        return {
            "applied": self.applied,
            "reason": self.reason,
            "translation_m": round(self.translation_m, 5),
            "rotation_deg": round(self.rotation_deg, 4),
            "residual_before_m": round(self.residual_before_m, 5),
            "residual_after_m": round(self.residual_after_m, 5),
            "views": self.views,
            "swing_views": self.swing_views,
            "swing_mean_deg": round(self.swing_mean_deg, 3),
            "resegmented": self.resegmented,
        }


@dataclass(frozen=True)
class _View:
    index: int
    p_cam: np.ndarray  # (K, 3) float64, camera frame: the sources
    n_cam: np.ndarray  # (K, 3) float64 unit normals, camera frame
    q_cam: np.ndarray  # (L, 3) the targets (p_cam itself when thinned by voxels)
    m_cam: np.ndarray  # (L, 3) their unit normals
    tree: cKDTree  # of q_cam: distances do not change when F moves the views


def _views(
    crops: list[Crop | None], T_world_camera: np.ndarray, s: RefineSettings,
    map_parts: Callable[..., Iterable[Any]] = map,
) -> list[_View]:  # fmt: skip
    """Each view's sources and targets, camera frame, thinned as `s.thinning` says (drawn
    with the seeded generator, view after view), with normals: the smallest principal axis of
    their `normal_neighbours` nearest thinned points. The random draws are made in turn and
    the rest of each view by `map_parts` (a pool's, side by side): the same bits either way."""
    rng = np.random.default_rng(s.seed)
    present = [
        (i, c) for i, c in enumerate(crops) if c is not None and len(c.points_m) >= s.min_points
    ]
    if s.thinning != "random":
        return [v for v in (_voxel_view(i, c, T_world_camera[i], s, rng) for i, c in present)
                if v is not None]  # fmt: skip
    drawn = []
    for i, crop in present:
        raw: np.ndarray | None = None
        n = len(crop.points_m)
        if n > s.raw_points:
            raw, n = np.sort(rng.choice(n, s.raw_points, replace=False)), s.raw_points
        if n < max(s.min_points, s.normal_neighbours):
            continue
        targets = np.arange(n)
        if n > s.max_target_points:
            targets = np.sort(rng.choice(n, s.max_target_points, replace=False))
        sources = targets
        if len(targets) > s.max_points_per_view:
            sources = targets[np.sort(rng.choice(len(targets), s.max_points_per_view,
                                                 replace=False))]  # fmt: skip
        drawn.append((i, crop, T_world_camera[i], raw, targets, sources, s.normal_neighbours))
    return _in_halves(map_parts, _planar_view, drawn)


def _in_halves(map_parts: Callable[..., Iterable[Any]], fn: Callable[[Any], Any],
               items: list[Any]) -> list[Any]:  # fmt: skip
    """[fn(x) for x in items], its two halves given to `map_parts` (one task each on a pool)."""
    h = (len(items) + 1) // 2
    return [y for part in map_parts(lambda xs: [fn(x) for x in xs], [items[:h], items[h:]])
            for y in part]  # fmt: skip


def _camera_points(crop: Crop, T_world_camera: np.ndarray) -> np.ndarray:
    T_cw = np.linalg.inv(T_world_camera)
    world = crop.points_m.astype(np.float64) + crop.origin_m
    return np.asarray(world @ T_cw[:3, :3].T + T_cw[:3, 3])


def _voxel_view(i: int, crop: Crop, T_world_camera: np.ndarray, s: RefineSettings,
                rng: np.random.Generator) -> _View | None:  # fmt: skip
    """One point per `voxel_m` voxel, `max_points_per_view` of them drawn, sources and
    targets alike."""
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(_camera_points(crop, T_world_camera)))
    thinned = np.asarray(pc.voxel_down_sample(s.voxel_m).points)
    if len(thinned) < s.min_points:
        return None
    p = thinned
    if len(p) > s.max_points_per_view:
        p = p[np.sort(rng.choice(len(p), s.max_points_per_view, replace=False))]
    _, near = cKDTree(thinned).query(p, k=s.normal_neighbours)
    patch = thinned[near] - thinned[near].mean(1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("kni,knj->kij", patch, patch))
    return _View(i, p, vectors[:, :, 0], p, vectors[:, :, 0], cKDTree(p))


def _planar_view(args: tuple[Any, ...]) -> _View:
    """The drawn raw points (`raw`; all when None), the `targets` and `sources` among them,
    each put on the plane of its k nearest drawn points."""
    i, crop, T_world_camera, raw, targets, sources, k = args
    cam = _camera_points(crop, T_world_camera)
    if raw is not None:
        cam = cam[raw]
    _, near = cKDTree(cam).query(cam[targets], k=k)
    centre = cam[near].mean(1)
    patch = cam[near] - centre[:, None]
    _, vectors = np.linalg.eigh(np.matmul(patch.transpose(0, 2, 1), patch))
    n = np.ascontiguousarray(vectors[:, :, 0])
    at = cam[targets]
    on = at - np.einsum("ij,ij->i", at - centre, n)[:, None] * n
    pick = np.searchsorted(targets, sources)
    return _View(i, on[pick], n[pick], on, n, cKDTree(on))


def _pairs(
    views: list[_View], s: RefineSettings, reach_m: float, stride: int = 1
) -> list[tuple[int, int]]:
    """Each `stride`-th view with the views `pair_offsets` later in the turn (wrapping round),
    of the offsets whose `pair_reach_m` admits the reach `reach_m`."""
    m = len(views)
    offsets = [k for k, r in zip(s.pair_offsets, s.pair_reach_m, strict=True) if reach_m <= r]
    return sorted({(a, (a + k) % m) for a in range(0, m, stride) for k in offsets if k % m})


@dataclass(frozen=True)
class _Matches:
    """Point-to-plane matches between paired views placed at poses T (one per view)."""

    fa: np.ndarray  # (M,) flat index of each match's source point
    owner: np.ndarray  # (P,) the view of every flat source point
    p_cam: np.ndarray  # (P, 3) camera-frame sources
    p_g: np.ndarray  # (P, 3) the sources placed in G
    tb: np.ndarray  # (M,) the view of each match's target
    q_cam: np.ndarray  # (M, 3) each match's target point, camera frame
    q_g: np.ndarray  # (M, 3) the same placed in G
    R: np.ndarray  # (V, 3, 3) the views' rotations
    r: np.ndarray  # (M,) signed point-to-plane residuals, metres
    normal: np.ndarray  # (M, 3) the target's normal in G
    cost: float  # the truncated cost (see `_matches`)


def _matches(views: list[_View], pairs: list[tuple[int, int]], T: np.ndarray,
             distance_m: float, s_cos: float,
             map_parts: Callable[..., Iterable[Any]] = map) -> _Matches:  # fmt: skip
    """Each source point's nearest target point of its paired view within `distance_m` whose
    normal is within the angle of cosine `s_cos`; the truncated cost is the mean of min(r^2,
    distance^2) over every source point, one without a match counting distance^2. Each target
    view's matches are found by `map_parts` (side by side on a pool's), joined in order."""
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

    def into(b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        flat = np.concatenate([start[a] + np.arange(sizes[a]) for a in sources[b]])
        # Into b's camera frame, where its tree was built (rigid: the same distances).
        T_b_G = np.linalg.inv(T[b])
        d, j = views[b].tree.query(p_G[flat] @ T_b_G[:3, :3].T + T_b_G[:3, 3],
                                   distance_upper_bound=distance_m)  # fmt: skip
        ok = np.isfinite(d)
        j = j[ok]
        # A neighbour on a surface facing another way (the garment's other layer) is none.
        m = views[b].m_cam[j] @ R[b].T
        near = np.abs(np.einsum("ij,ij->i", n_G[flat[ok]], m)) >= s_cos
        return flat[ok][near], views[b].q_cam[j[near]], m[near], len(flat)

    found = _in_halves(map_parts, into, list(sources))
    fa = np.concatenate([f[0] for f in found])
    tb = np.concatenate([np.full(len(f[0]), b) for b, f in zip(sources, found, strict=True)])
    q_cam, normal = np.concatenate([f[1] for f in found]), np.concatenate([f[2] for f in found])
    total = sum(f[3] for f in found)
    outliers = total - len(fa)
    q_G = np.einsum("kij,kj->ki", R[tb], q_cam) + T[tb, :3, 3]
    r = np.einsum("ij,ij->i", normal, p_G[fa] - q_G)
    cost = float(np.minimum(r * r, distance_m**2).sum()) + outliers * distance_m**2
    return _Matches(fa, owner, p_cam, p_G, tb, q_cam, q_G, R, r, normal, cost / max(total, 1))


def _system(
    views: list[_View], pairs: list[tuple[int, int]], T_G_camera: np.ndarray, F: np.ndarray,
    distance_m: float, s_cos: float = 0.0, map_parts: Callable[..., Iterable[Any]] = map,
) -> tuple[np.ndarray, np.ndarray, float, int]:  # fmt: skip
    """Normal equations (6x6, 6) of the point-to-plane residuals within `distance_m` at the
    common correction F, the truncated cost, and the number of residuals."""
    m = _matches(views, pairs, np.stack([T_G_camera[v.index] for v in views]) @ F, distance_m,
                 s_cos, map_parts)  # fmt: skip
    # r moves with F @ exp(omega, v) as n . R (omega x p + v) for each side's camera point p:
    # d r / d omega = p x (R^T n), d r / d v = R^T n.
    a_side = np.einsum("kji,kj->ki", m.R[m.owner[m.fa]], m.normal)
    b_side = np.einsum("kji,kj->ki", m.R[m.tb], m.normal)
    J = np.concatenate(
        [np.cross(m.p_cam[m.fa], a_side) - np.cross(m.q_cam, b_side), a_side - b_side], 1
    )
    return J.T @ J, J.T @ m.r, m.cost, len(m.r)


def _swing(
    views: list[_View], pairs: list[tuple[int, int]], T: np.ndarray, s: RefineSettings,
    s_cos: float, report: RefineReport, map_parts: Callable[..., Iterable[Any]] = map,
) -> np.ndarray:  # fmt: skip
    """Each view turned about the grasp point (G's origin) by its own small horizontal-axis
    rotation (the garment's swing), fitted jointly, the views' mean rotation held at zero and
    the turn about the wrist axis left as reported; (V, 4, 4) poses."""
    n = len(views)
    omega = np.zeros((n, 2))
    bound = np.radians(s.max_swing_deg)

    def placed(w: np.ndarray) -> np.ndarray:
        turn = np.tile(np.eye(4), (n, 1, 1))
        turn[:, :3, :3] = Rotation.from_rotvec(np.c_[w, np.zeros(n)]).as_matrix()
        return np.asarray(turn @ T)

    mean_rows = np.tile(np.eye(2), (1, n))  # (2, 2n): the sum of every view's rotation
    for distance in s.swing_distance_m:
        m = _matches(views, pairs, placed(omega), distance, s_cos, map_parts)
        if len(m.r) < 2 * n:
            return T
        # n . (R(w) p) moves as w . (p x n) for a rotation about the origin.
        ja, jb = np.cross(m.p_g[m.fa], m.normal)[:, :2], -np.cross(m.q_g, m.normal)[:, :2]
        # Every row has its two views' columns (a pair is two different views), each set once.
        J = np.zeros((len(m.r), 2 * n))
        rows = np.arange(len(m.r))[:, None]
        J[rows, 2 * m.owner[m.fa][:, None] + np.arange(2)] = ja
        J[rows, 2 * m.tb[:, None] + np.arange(2)] = jb
        H, g = J.T @ J, J.T @ m.r
        scale = np.trace(H) / (2 * n)
        H = H + s.damping * scale * np.eye(2 * n) + scale * mean_rows.T @ mean_rows
        w = omega.ravel()
        g = g + s.damping * scale * w + scale * mean_rows.T @ (mean_rows @ w)
        omega = (w - np.linalg.solve(H, g)).reshape(n, 2)
        angle = np.linalg.norm(omega, axis=1)
        omega[angle > bound] = 0.0  # a view that swung past the bound keeps its pose
    before = _matches(views, pairs, T, s.swing_distance_m[-1], s_cos, map_parts).cost
    after = _matches(views, pairs, placed(omega), s.swing_distance_m[-1], s_cos, map_parts).cost
    if s.swing_min_gain is not None and not np.sqrt(after) < (1.0 - s.swing_min_gain) * np.sqrt(
        before
    ):
        return T
    report.swing_views = int((np.linalg.norm(omega, axis=1) > 0).sum())
    report.swing_mean_deg = float(np.degrees(np.linalg.norm(omega, axis=1).mean()))
    return placed(omega)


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
    map_parts: Callable[..., Iterable[Any]] = map,
) -> np.ndarray:
    """The camera poses in G with one common correction F fitted (see the module).

    Parameters
    ----------
    crops : N segmented crops (support planes already cut), None where a frame has none.
    T_world_camera : (N, 4, 4) float64, reported.
    T_G_camera : (N, 4, 4) float64, reported, in the gravity-aligned gripper frame.
    map_parts : how the views' planes and each target view's matches are computed (`map` in
        turn, a pool's side by side); the same bits either way.

    Returns
    -------
    (N, 4, 4) float64: T_G_camera @ F, or T_G_camera itself when the correction is refused.
    """
    s = settings or RefineSettings()
    report = report if report is not None else RefineReport()
    views = _views(crops, T_world_camera, s, map_parts)
    report.views = len(views)
    if len(views) < 3:
        report.reason = f"{len(views)} views hold points; at least 3 are needed"
        return T_G_camera
    final = s.max_distance_m[-1]
    pairs = _pairs(views, s, final)  # every offset's, at the narrowest reach
    fit_pairs = _pairs(views, s, final, s.fit_source_stride)
    cos_max = (
        float(np.cos(np.radians(s.max_normal_angle_deg))) if s.max_normal_angle_deg < 90 else 0.0
    )
    F = np.eye(4)
    step_m = float("inf")
    schedule = list(s.max_distance_m)
    for k in range(len(schedule) + s.max_extra_steps):
        if k >= len(schedule) and step_m <= s.converged_m:
            break  # past the schedule, steps at the narrowest reach only until it settles
        distance = schedule[k] if k < len(schedule) else final
        H, g, _, count = _system(views, _pairs(views, s, distance, s.fit_source_stride),
                                 T_G_camera, F, distance, cos_max, map_parts)  # fmt: skip
        if count < 6:
            break
        # A weak prior pulls F towards the reported poses along what the views cannot see
        # (a shift along, a turn about the wrist axis), so that F does not wander there.
        prior = s.damping * np.trace(H) / 6.0
        xi = -np.linalg.solve(H + prior * np.eye(6), g + prior * _log(F))
        F = F @ _exp(xi)
        step_m = float(np.linalg.norm(xi[3:]) + np.linalg.norm(xi[:3]))  # 1 rad ~ 1 m
    _, _, before, _ = _system(views, fit_pairs, T_G_camera, np.eye(4), final, cos_max, map_parts)
    _, _, after, _ = _system(views, fit_pairs, T_G_camera, F, final, cos_max, map_parts)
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
    elif s.min_gain is not None and not after < (1.0 - s.min_gain) * before:
        report.reason = (
            f"the views did not come closer ({after * 1000:.2f} mm against {before * 1000:.2f})"
        )
    else:
        report.applied, report.reason = True, "applied"
        report.correction = F
    posed = np.asarray(T_G_camera @ F) if report.applied else np.array(T_G_camera, copy=True)
    if s.swing:
        index = [v.index for v in views]
        posed[index] = _swing(views, pairs, posed[index], s, cos_max, report, map_parts)
    return posed
