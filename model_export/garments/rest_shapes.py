"""A second garment family: 3-D rest shapes fitted around a procedural mannequin in T-pose.

Commercial 3-D garment assets are modelled around a body, not sewn from flat panels. This
family is made that way, with style parameters and a meshing of its own: the mannequin is a
union of rounded primitives (elliptic torso and pelvis, capsule arms, legs and neck), the
garment is the surface at an ease offset around the body parts it covers (marching cubes on a
2 cm grid, then vertex clustering to about 2.2 cm edges), and its openings (hem, sleeve or leg
ends, neck, waist) are cut where the garment ends. A towel is a sheet curved around a cylinder.

Ranges (stated once, here): body height 1.1-1.95 m (children's to XXL), girth x0.85-1.3;
ease 1-7 cm (fitted to oversized); T-shirt sleeves 0.1-0.45 of the arm (cap to elbow), hem
0.55-1.0 of the torso below the shoulder; shirt sleeves 0.75-1.0 (3/4 to long), hem 0.75-1.15;
pants legs 0.85-1.0 of the leg, shorts 0.12-0.5 (hot pants to knee), leg ease 1-8 cm (slim to
wide, capped where the two legs would merge); towel long side 0.3-1.5 m, aspect 1-3, curvature
radius 0.15-1 m. Every item is drawn from its seed and hung by the product's own solver
(`model_export.garments.cloth`).

`Style` holds what the second draw (`draw=2`, wide-set configurations from 10,000 on) varies
beyond that, in the ways third-party 3-D assets differ from one another: arms modelled
0-40 degrees below the horizontal (A-pose, not only T-pose), legs spread by up to 0.5 torso
half-widths at the feet, a raised collar of 2-7 cm on half of the shirts, and the cloth's
resolution (vertex clustering at 1.8-3.2 cm; the first draw always 2.2 cm). The first draw's
items stay as they were, bit for bit: the second draw's choices come from a stream of their own.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import open3d as o3d
from skimage.measure import marching_cubes

from model_export.garments.cloth import (
    SimConfig,
    cloth_from_rest_shape,
    edge_strain,
    settle_hanging,
)
from model_export.garments.hanging import DEFAULT_SIM, random_rotation
from model_export.garments.patterns import sample_fabric

GRID_M = 0.02
CLUSTER_M = 0.022
LEG_SPACING = 0.6  # hip joints at +-0.6 torso half-widths
REST_SHAPE_CLASSES = ("pants", "shorts", "shirt", "tshirt", "towel")
REST_GRASPS = ("random", "lowest")


@dataclass(frozen=True)
class Body:
    """Mannequin proportions, metres; z up, feet at 0, facing +y, arms along +-x."""

    height_m: float
    girth: float

    @property
    def shoulder_z(self) -> float:
        return 0.82 * self.height_m

    @property
    def waist_z(self) -> float:
        return 0.6 * self.height_m

    @property
    def crotch_z(self) -> float:
        return 0.47 * self.height_m

    @property
    def torso_ab(self) -> tuple[float, float]:
        return 0.095 * self.height_m * self.girth, 0.06 * self.height_m * self.girth

    @property
    def arm_r(self) -> float:
        return 0.027 * self.height_m * self.girth

    @property
    def arm_len(self) -> float:
        return 0.36 * self.height_m

    @property
    def leg_r(self) -> float:
        return 0.03 * self.height_m * self.girth


def _capsule(p: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1) - r


def _elliptic_slab(p: np.ndarray, a: float, b: float, z0: float, z1: float) -> np.ndarray:
    radial = (np.sqrt((p[..., 0] / a) ** 2 + (p[..., 1] / b) ** 2) - 1.0) * min(a, b)
    vertical = np.maximum(z0 - p[..., 2], p[..., 2] - z1)
    return np.maximum(radial, vertical)


def _smooth_union(d1: np.ndarray, d2: np.ndarray, k: float = 0.04) -> np.ndarray:
    h = np.clip(0.5 + 0.5 * (d2 - d1) / k, 0.0, 1.0)
    return d2 * (1 - h) + d1 * h - k * h * (1 - h)


@dataclass(frozen=True)
class Style:
    """How an item of the second draw departs from the first (the defaults are the first)."""

    arm_drop_rad: float = 0.0  # arms below the horizontal
    leg_spread: float = 0.1  # feet this many torso half-widths outside the hip joints
    collar_m: float = 0.0  # a raised collar's height above the shoulders (shirts)
    cluster_m: float = CLUSTER_M

    @staticmethod
    def draw(rng: np.random.Generator, class_name: str) -> Style:
        """The second draw's style of one item."""
        arm_drop = np.radians(rng.uniform(0.0, 40.0))
        spread = rng.uniform(0.1, 0.6)
        collar = rng.uniform(0.02, 0.07) if class_name == "shirt" and rng.random() < 0.5 else 0.0
        cluster = rng.uniform(0.018, 0.032)
        return Style(float(arm_drop), float(spread), float(collar), float(cluster))


def _arm_axis(body: Body, side: float, style: Style) -> tuple[np.ndarray, np.ndarray]:
    """Start (at the shoulder, inside the torso) and unit direction of one arm."""
    a, _ = body.torso_ab
    start = np.array([side * 0.5 * a, 0.0, body.shoulder_z - body.arm_r])
    c, s = np.cos(style.arm_drop_rad), np.sin(style.arm_drop_rad)
    return start, np.array([side * c, 0.0, -s])


def _upper_sdf(p: np.ndarray, body: Body, sleeve_frac: float, style: Style = Style(),
               neck_r: float = 0.0) -> np.ndarray:  # fmt: skip
    a, b = body.torso_ab
    d = _elliptic_slab(p, a, b, body.crotch_z - 0.1, body.shoulder_z)
    reach = a + sleeve_frac * body.arm_len + 0.05
    for side in (-1.0, 1.0):
        start, direction = _arm_axis(body, side, style)
        if style.arm_drop_rad == 0.0:  # the first draw's arithmetic, bit for bit
            end = np.array([side * reach, 0.0, body.shoulder_z - body.arm_r])
        else:
            end = start + (reach - 0.5 * a) * direction
        d = _smooth_union(d, _capsule(p, start, end, body.arm_r))
    if style.collar_m > 0.0:
        top = np.array([0.0, 0.0, body.shoulder_z + 0.3])
        neck = _capsule(p, np.array([0.0, 0.0, body.shoulder_z - 0.1]), top, neck_r)
        d = _smooth_union(d, neck)
    return d


def _lower_sdf(p: np.ndarray, body: Body, style: Style = Style()) -> np.ndarray:
    a, b = body.torso_ab
    d = _elliptic_slab(p, 0.95 * a, 1.1 * b, body.crotch_z, body.waist_z + 0.1)
    for side in (-1.0, 1.0):
        hip = np.array([side * LEG_SPACING * a, 0.0, body.crotch_z + 0.02])
        foot = np.array([side * (LEG_SPACING + style.leg_spread) * a, 0.0, 0.0])
        d = _smooth_union(d, _capsule(p, hip, foot, body.leg_r))
    return d


def _surface(sdf, lo: np.ndarray, hi: np.ndarray, ease: float) -> tuple[np.ndarray, np.ndarray]:
    axes = [np.arange(lo[i], hi[i] + GRID_M, GRID_M) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    verts, faces, _, _ = marching_cubes(sdf(grid) - ease, level=0.0, spacing=(GRID_M,) * 3)
    return verts + lo, faces.astype(np.int64)


def _keep_faces(verts: np.ndarray, faces: np.ndarray, keep,
                cluster_m: float = CLUSTER_M) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Only the faces whose centroid `keep` accepts, clustered to cloth resolution, one piece."""
    centroid = verts[faces].mean(axis=1)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts),
                                     o3d.utility.Vector3iVector(faces[keep(centroid)]))  # fmt: skip
    mesh = mesh.simplify_vertex_clustering(voxel_size=cluster_m)
    mesh.remove_degenerate_triangles()
    mesh.remove_duplicated_triangles()
    mesh.remove_non_manifold_edges()
    labels, counts, _ = mesh.cluster_connected_triangles()
    labels = np.asarray(labels)
    mesh.remove_triangles_by_mask(labels != int(np.argmax(np.asarray(counts))))
    mesh.remove_unreferenced_vertices()
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles, dtype=np.int32)


def _upper(body: Body, rng: np.random.Generator, shirt: bool,
           style: Style = Style()) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    sleeve = rng.uniform(0.75, 1.0) if shirt else rng.uniform(0.1, 0.45)
    hem_frac = rng.uniform(0.75, 1.15) if shirt else rng.uniform(0.55, 1.0)
    ease = rng.uniform(0.01, 0.07)
    a, b = body.torso_ab
    hem_z = body.shoulder_z - hem_frac * (body.shoulder_z - body.crotch_z)
    neck_r = rng.uniform(0.07, 0.11) * (1.0 if shirt else rng.uniform(1.0, 1.4))
    neck_drop = rng.uniform(0.0, 0.04) if shirt else rng.uniform(0.0, 0.12)  # crew or V-ish
    drop = style.arm_drop_rad
    drawn_sleeve = sleeve
    while drop > 0.0:
        # A dropped sleeve is long enough for its cut to clear the torso, and its end stays
        # above the hem (else the arms are raised until it does, back to level at the most).
        clear = 0.5 * a + ease + 0.02 + (body.arm_r + ease + 0.02) * np.sin(drop)
        sleeve = max(drawn_sleeve, (clear / np.cos(drop) - 0.5 * a) / body.arm_len)
        along = 0.5 * a + sleeve * body.arm_len
        low = body.shoulder_z - body.arm_r - along * np.sin(drop)
        low -= (body.arm_r + ease) * np.cos(drop)
        if low > hem_z + 0.05:
            break
        drop = drop - np.radians(5.0) if drop > np.radians(5.0) else 0.0
    if drop == 0.0:
        sleeve = drawn_sleeve
    style = replace(style, arm_drop_rad=float(drop))
    sleeve_end = a + sleeve * body.arm_len
    sleeve_len = 0.5 * a + sleeve * body.arm_len  # along the arm from its start
    arm_low = body.shoulder_z - body.arm_r - sleeve_len * np.sin(style.arm_drop_rad)
    collar_top = body.shoulder_z + ease + 0.015 + style.collar_m
    lo = np.array([-sleeve_end - 0.15, -b - 0.15, min(hem_z, arm_low) - 0.2])
    hi = np.array([sleeve_end + 0.15, b + 0.15,
                   body.shoulder_z + (0.15 if style.collar_m == 0.0 else 0.45)])  # fmt: skip
    tube_r = max(neck_r - ease, 0.03)
    verts, faces = _surface(lambda p: _upper_sdf(p, body, sleeve, style, tube_r), lo, hi, ease)

    def keep(c: np.ndarray) -> np.ndarray:
        if style.collar_m > 0.0:  # the collar stands: cut its top, nothing else at the neck
            in_neck = c[:, 2] > collar_top
        else:
            in_neck = (np.hypot(c[:, 0], c[:, 1] * 0.8) < neck_r) & (
                c[:, 2] > body.shoulder_z - neck_drop * (c[:, 1] > 0)
            )
        if style.arm_drop_rad == 0.0:
            in_sleeve = np.abs(c[:, 0]) < sleeve_end
        else:  # cut each sleeve square to its arm, on the sleeve's tube only
            start, direction = _arm_axis(body, 1.0, style)
            rel = np.stack([np.abs(c[:, 0]) - start[0], c[:, 1], c[:, 2] - start[2]], axis=1)
            along = rel @ direction
            across = np.sqrt(np.maximum((rel**2).sum(1) - along**2, 0.0))
            in_sleeve = (along < sleeve_len) | (across > body.arm_r + ease + 0.03)
        return (c[:, 2] > hem_z) & in_sleeve & ~in_neck

    return _keep_faces(verts, faces, keep, style.cluster_m)


def _lower(body: Body, rng: np.random.Generator, shorts: bool,
           style: Style = Style()) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    leg = rng.uniform(0.12, 0.5) if shorts else rng.uniform(0.85, 1.0)
    a, b = body.torso_ab
    # Wider than this and the two legs' tubes would merge into a skirt.
    ease = min(rng.uniform(0.01, 0.08), LEG_SPACING * a - body.leg_r - 0.015)
    hem_z = body.crotch_z * (1.0 - leg)
    waist_z = body.waist_z + rng.uniform(-0.04, 0.04)
    # The first draw's box, bit for bit; a wider stance widens it.
    half = a
    if style.leg_spread != Style().leg_spread:
        half = max(a, (LEG_SPACING + style.leg_spread) * a + body.leg_r)
    lo = np.array([-half - 0.2, -b - 0.2, hem_z - 0.1])
    hi = np.array([half + 0.2, b + 0.2, waist_z + 0.15])
    verts, faces = _surface(lambda p: _lower_sdf(p, body, style), lo, hi, ease)
    return _keep_faces(verts, faces, lambda c: (c[:, 2] > hem_z) & (c[:, 2] < waist_z),
                       style.cluster_m)  # fmt: skip


def _towel(rng: np.random.Generator, cluster_m: float = CLUSTER_M) -> tuple[np.ndarray, np.ndarray]:
    long_side = rng.uniform(0.3, 1.5)
    short_side = long_side / rng.uniform(1.0, 3.0)
    radius = rng.uniform(0.15, 1.0)
    nu = max(int(round(short_side / cluster_m)), 2) + 1
    nv = max(int(round(long_side / cluster_m)), 2) + 1
    u, v = np.meshgrid(np.linspace(0, short_side, nu), np.linspace(0, long_side, nv), indexing="ij")
    phi = (u - short_side / 2) / radius
    verts = np.stack([radius * np.sin(phi), radius * (1 - np.cos(phi)), v], -1).reshape(-1, 3)
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([a, c, d], -1).reshape(-1, 3)])  # fmt: skip
    return verts, faces.astype(np.int32)


def rest_shape_garment(
    class_name: str, item_seed: int, draw: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """One garment of this family at rest: (V, 3) float64 metres (z up, lowest point at 0),
    (F, 3) int32, an open surface with its openings cut. `draw` 2 adds the `Style` choices."""
    if draw not in (1, 2):
        raise ValueError(f"unknown draw {draw}; expected 1 or 2")
    klass = REST_SHAPE_CLASSES.index(class_name)
    rng = np.random.default_rng([item_seed, klass, 0x3D])
    style = Style() if draw == 1 else Style.draw(np.random.default_rng([item_seed, klass, 0x3F]),
                                                 class_name)  # fmt: skip
    body = Body(height_m=rng.uniform(1.1, 1.95), girth=rng.uniform(0.85, 1.3))
    if class_name == "towel":
        verts, faces = _towel(rng, style.cluster_m)
    elif class_name in ("shirt", "tshirt"):
        verts, faces = _upper(body, rng, class_name == "shirt", style)
    else:
        verts, faces = _lower(body, rng, class_name == "shorts", style)
    verts = verts - [verts[:, 0].mean(), verts[:, 1].mean(), verts[:, 2].min()]
    return verts, faces


@dataclass(frozen=True)
class HungRestShape:
    """A settled rest-shape garment: (V, 3) float32 metres, gripper frame (pin at the origin)."""

    vertices_gripper_m: np.ndarray
    faces: np.ndarray
    settled: bool
    mean_stretch: float


def hang_rest_mesh(
    vertices_m: np.ndarray,
    faces: np.ndarray,
    class_name: str,
    grasp_mode: str,
    rng: np.random.Generator,
    sim: SimConfig = DEFAULT_SIM,
) -> HungRestShape:
    """Dress a 3-D rest mesh in a fabric of its class, grasp it at a point drawn by area (or
    regrasp it at its lowest) from a random orientation, and let it settle (XPBD)."""
    if grasp_mode not in REST_GRASPS:
        raise ValueError(f"grasp mode {grasp_mode!r} is not one of {REST_GRASPS}")
    cloth = cloth_from_rest_shape(vertices_m, faces, sample_fabric(class_name, rng))
    pin = int(rng.choice(len(cloth.mass_kg), p=cloth.mass_kg / cloth.mass_kg.sum()))
    x = vertices_m @ random_rotation(rng).T
    x, _, settled = settle_hanging(cloth, x - x[pin], pin, sim)
    if grasp_mode == "lowest":
        pin = int(np.argmin(x[:, 2]))
        x, _, settled = settle_hanging(cloth, x, pin, sim)
    return HungRestShape(
        vertices_gripper_m=(x - x[pin]).astype(np.float32),
        faces=faces,
        settled=settled,
        mean_stretch=float(np.abs(edge_strain(cloth, x)).mean()),
    )
