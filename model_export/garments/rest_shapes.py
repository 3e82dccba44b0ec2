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
"""

from __future__ import annotations

from dataclasses import dataclass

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


def _upper_sdf(p: np.ndarray, body: Body, sleeve_frac: float) -> np.ndarray:
    a, b = body.torso_ab
    d = _elliptic_slab(p, a, b, body.crotch_z - 0.1, body.shoulder_z)
    reach = a + sleeve_frac * body.arm_len + 0.05
    for side in (-1.0, 1.0):
        start = np.array([side * 0.5 * a, 0.0, body.shoulder_z - body.arm_r])
        end = np.array([side * reach, 0.0, body.shoulder_z - body.arm_r])
        d = _smooth_union(d, _capsule(p, start, end, body.arm_r))
    return d


def _lower_sdf(p: np.ndarray, body: Body) -> np.ndarray:
    a, b = body.torso_ab
    d = _elliptic_slab(p, 0.95 * a, 1.1 * b, body.crotch_z, body.waist_z + 0.1)
    for side in (-1.0, 1.0):
        hip = np.array([side * LEG_SPACING * a, 0.0, body.crotch_z + 0.02])
        foot = np.array([side * (LEG_SPACING + 0.1) * a, 0.0, 0.0])
        d = _smooth_union(d, _capsule(p, hip, foot, body.leg_r))
    return d


def _surface(sdf, lo: np.ndarray, hi: np.ndarray, ease: float) -> tuple[np.ndarray, np.ndarray]:
    axes = [np.arange(lo[i], hi[i] + GRID_M, GRID_M) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    verts, faces, _, _ = marching_cubes(sdf(grid) - ease, level=0.0, spacing=(GRID_M,) * 3)
    return verts + lo, faces.astype(np.int64)


def _keep_faces(verts: np.ndarray, faces: np.ndarray, keep) -> tuple[np.ndarray, np.ndarray]:
    """Only the faces whose centroid `keep` accepts, clustered to cloth resolution, one piece."""
    centroid = verts[faces].mean(axis=1)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts),
                                     o3d.utility.Vector3iVector(faces[keep(centroid)]))  # fmt: skip
    mesh = mesh.simplify_vertex_clustering(voxel_size=CLUSTER_M)
    mesh.remove_degenerate_triangles()
    mesh.remove_duplicated_triangles()
    mesh.remove_non_manifold_edges()
    labels, counts, _ = mesh.cluster_connected_triangles()
    labels = np.asarray(labels)
    mesh.remove_triangles_by_mask(labels != int(np.argmax(np.asarray(counts))))
    mesh.remove_unreferenced_vertices()
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles, dtype=np.int32)


def _upper(body: Body, rng: np.random.Generator, shirt: bool) -> tuple[np.ndarray, np.ndarray]:
    sleeve = rng.uniform(0.75, 1.0) if shirt else rng.uniform(0.1, 0.45)
    hem_frac = rng.uniform(0.75, 1.15) if shirt else rng.uniform(0.55, 1.0)
    ease = rng.uniform(0.01, 0.07)
    a, b = body.torso_ab
    hem_z = body.shoulder_z - hem_frac * (body.shoulder_z - body.crotch_z)
    neck_r = rng.uniform(0.07, 0.11) * (1.0 if shirt else rng.uniform(1.0, 1.4))
    neck_drop = rng.uniform(0.0, 0.04) if shirt else rng.uniform(0.0, 0.12)  # crew or V-ish
    sleeve_end = a + sleeve * body.arm_len
    lo = np.array([-sleeve_end - 0.15, -b - 0.15, hem_z - 0.2])
    hi = np.array([sleeve_end + 0.15, b + 0.15, body.shoulder_z + 0.15])
    verts, faces = _surface(lambda p: _upper_sdf(p, body, sleeve), lo, hi, ease)

    def keep(c: np.ndarray) -> np.ndarray:
        in_neck = (np.hypot(c[:, 0], c[:, 1] * 0.8) < neck_r) & (
            c[:, 2] > body.shoulder_z - neck_drop * (c[:, 1] > 0)
        )
        return (c[:, 2] > hem_z) & (np.abs(c[:, 0]) < sleeve_end) & ~in_neck

    return _keep_faces(verts, faces, keep)


def _lower(body: Body, rng: np.random.Generator, shorts: bool) -> tuple[np.ndarray, np.ndarray]:
    leg = rng.uniform(0.12, 0.5) if shorts else rng.uniform(0.85, 1.0)
    a, b = body.torso_ab
    # Wider than this and the two legs' tubes would merge into a skirt.
    ease = min(rng.uniform(0.01, 0.08), LEG_SPACING * a - body.leg_r - 0.015)
    hem_z = body.crotch_z * (1.0 - leg)
    waist_z = body.waist_z + rng.uniform(-0.04, 0.04)
    lo = np.array([-a - 0.2, -b - 0.2, hem_z - 0.1])
    hi = np.array([a + 0.2, b + 0.2, waist_z + 0.15])
    verts, faces = _surface(lambda p: _lower_sdf(p, body), lo, hi, ease)
    return _keep_faces(verts, faces, lambda c: (c[:, 2] > hem_z) & (c[:, 2] < waist_z))


def _towel(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    long_side = rng.uniform(0.3, 1.5)
    short_side = long_side / rng.uniform(1.0, 3.0)
    radius = rng.uniform(0.15, 1.0)
    nu = max(int(round(short_side / CLUSTER_M)), 2) + 1
    nv = max(int(round(long_side / CLUSTER_M)), 2) + 1
    u, v = np.meshgrid(np.linspace(0, short_side, nu), np.linspace(0, long_side, nv), indexing="ij")
    phi = (u - short_side / 2) / radius
    verts = np.stack([radius * np.sin(phi), radius * (1 - np.cos(phi)), v], -1).reshape(-1, 3)
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([a, c, d], -1).reshape(-1, 3)])  # fmt: skip
    return verts, faces.astype(np.int32)


def rest_shape_garment(class_name: str, item_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One garment of this family at rest: (V, 3) float64 metres (z up, lowest point at 0),
    (F, 3) int32, an open surface with its openings cut."""
    rng = np.random.default_rng([item_seed, REST_SHAPE_CLASSES.index(class_name), 0x3D])
    body = Body(height_m=rng.uniform(1.1, 1.95), girth=rng.uniform(0.85, 1.3))
    if class_name == "towel":
        verts, faces = _towel(rng)
    elif class_name in ("shirt", "tshirt"):
        verts, faces = _upper(body, rng, shirt=class_name == "shirt")
    else:
        verts, faces = _lower(body, rng, shorts=class_name == "shorts")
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
