"""Garments hanging from a gripper: the public API of the garment synthesiser.

An *item* is one garment (its pattern, mesh and fabric) drawn from ``item_seed``; a
*configuration* is that item grasped (``grasp_mode``) and settled under gravity, drawn from
``config_seed``. The same (class, item_seed, grasp_mode, config_seed) gives the same mesh bit
for bit on one machine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model_export.garments.cloth import ClothModel, SimConfig, build_cloth, edge_strain
from model_export.garments.cloth import settle_hanging as _settle
from model_export.garments.patterns import (
    WIDE,
    Fabric,
    Pattern,
    PatternRanges,
    sample_fabric,
    sample_pattern,
)
from model_export.garments.sewing import SewnMesh, sew_panels

GARMENT_CLASSES = ("pants", "shorts", "shirt", "tshirt", "towel")
GRASP_MODES = ("random", "lowest", "unfolding")
TARGET_VERTICES = 2500
EDGE_LENGTH_RANGE_M = (0.02, 0.025)
DEFAULT_SIM = SimConfig()
UNFOLDING_LANDMARKS = {
    "pants": ("waist_left", "waist_right"),
    "shorts": ("waist_left", "waist_right"),
    "shirt": ("shoulder_left", "shoulder_right"),
    "tshirt": ("shoulder_left", "shoulder_right"),
    "towel": ("corner_0", "corner_1", "corner_2", "corner_3"),
}

__all__ = ["GARMENT_CLASSES", "GRASP_MODES", "GarmentItem", "HungGarment", "SimConfig"]
__all__ += ["hang_garment", "make_item"]


@dataclass(frozen=True, eq=False)
class GarmentItem:
    """One garment at rest: pattern, sewn mesh (garment frame, metres), fabric and solver model."""

    class_name: str
    item_seed: int
    pattern: Pattern
    mesh: SewnMesh
    fabric: Fabric
    cloth: ClothModel

    @property
    def rest_vertices_m(self) -> np.ndarray:
        """(V, 3) float64, metres, garment frame (x across, z up, front at +y)."""
        return self.mesh.vertices_m

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) int32."""
        return self.mesh.faces


@dataclass(frozen=True, eq=False)
class HungGarment:
    """A settled configuration.

    ``vertices_gripper_m`` is (V, 3) float32, metres, in the gripper frame: origin at the grasp
    point (the pinned vertex), z up, the garment hanging towards -z.
    """

    vertices_gripper_m: np.ndarray
    faces: np.ndarray
    class_name: str
    item_seed: int
    grasp_mode: str
    config_seed: int
    grasp_vertex: int
    n_frames: int
    settled: bool
    mean_stretch: float


def make_item(class_name: str, item_seed: int, wide: bool = False) -> GarmentItem:
    """Draw one garment of ``class_name``: sizes, proportions, fabric and its rest mesh.

    ``wide`` draws from the domain-randomised ranges (`patterns.WIDE`, wide fabrics) with a
    seed stream of its own; the default is the original generator the replicas are made with.
    """
    if class_name not in GARMENT_CLASSES:
        raise ValueError(f"unknown garment class {class_name!r}; expected one of {GARMENT_CLASSES}")
    stream = [item_seed, GARMENT_CLASSES.index(class_name), 0x6A7] + ([0x71DE] if wide else [])
    rng = np.random.default_rng(stream)
    pattern = sample_pattern(class_name, rng, WIDE if wide else PatternRanges())
    fabric = sample_fabric(class_name, rng, wide)
    x, y = pattern.outline_m[:, 0], pattern.outline_m[:, 1]
    area_m2 = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    area_m2 *= 2.0 if pattern.two_panels else 1.0
    edge_m = float(np.clip(np.sqrt(2.0 * area_m2 / (np.sqrt(3.0) * TARGET_VERTICES)),
                           *EDGE_LENGTH_RANGE_M))  # fmt: skip
    mesh = sew_panels(pattern, edge_m, rng)
    return GarmentItem(class_name, item_seed, pattern, mesh, fabric, build_cloth(mesh, fabric))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def _fold(x: np.ndarray, rng: np.random.Generator, radius_m: float) -> np.ndarray:
    """Roll the sheet (lying in the xz plane, layered along y) over a random line, isometrically."""
    through = x[rng.integers(len(x)), [0, 2]]
    theta = rng.uniform(0.0, np.pi)
    direction = np.array([np.cos(theta), np.sin(theta)])
    normal = np.array([-direction[1], direction[0]]) * rng.choice([-1.0, 1.0])
    rel = x[:, [0, 2]] - through
    s = rel @ normal
    axis_y = x[:, 1].max() + radius_m
    rho = axis_y - x[:, 1]
    phi = np.clip(s / rho, 0.0, np.pi)
    perp = np.where(s / rho <= np.pi, rho * np.sin(phi), -(s - np.pi * rho))
    y_new = np.where(s / rho <= np.pi, axis_y - rho * np.cos(phi), axis_y + rho)
    moved = s > 0.0
    out = x.copy()
    plane = through + np.outer(rel @ direction, direction) + np.outer(perp, normal)
    out[moved, 0] = plane[moved, 0]
    out[moved, 2] = plane[moved, 1]
    out[moved, 1] = y_new[moved]
    return out


def start_pose(item: GarmentItem, pin: int, rng: np.random.Generator, crumple: bool) -> np.ndarray:
    """(V, 3) world positions, pin at the origin: the rest mesh, maybe folded, turned at random."""
    x = item.rest_vertices_m.copy()
    if crumple:
        for _ in range(int(rng.integers(1, 4))):
            x = _fold(x, rng, radius_m=0.02)
    x = x @ random_rotation(rng).T
    return x - x[pin]


def area_weighted_vertex(item: GarmentItem, rng: np.random.Generator) -> int:
    mass = item.cloth.mass_kg
    return int(rng.choice(len(mass), p=mass / mass.sum()))


def hang_garment(
    item: GarmentItem, grasp_mode: str, config_seed: int, sim: SimConfig = DEFAULT_SIM
) -> HungGarment:
    """Grasp ``item`` as ``grasp_mode`` says and let it settle hanging from the gripper.

    Parameters
    ----------
    grasp_mode : ``"random"`` (a vertex drawn by surface area, dropped from a flat or crumpled
        start), ``"lowest"`` (hung from a random point, then regrasped at its lowest vertex and
        released at the first) or ``"unfolding"`` (a shoulder, a waist corner, a towel corner).
    config_seed : seeds the grasp point and the start pose.

    Returns
    -------
    HungGarment with (V, 3) float32 vertices in metres, gripper frame (pin at the origin, z up).
    """
    if grasp_mode not in GRASP_MODES:
        raise ValueError(f"unknown grasp mode {grasp_mode!r}; expected one of {GRASP_MODES}")
    rng = np.random.default_rng(
        [
            config_seed,
            item.item_seed,
            GARMENT_CLASSES.index(item.class_name),
            GRASP_MODES.index(grasp_mode),
        ]
    )
    if grasp_mode == "unfolding":
        name = rng.choice(UNFOLDING_LANDMARKS[item.class_name])
        pin = item.mesh.landmarks[str(name)]
    else:
        pin = area_weighted_vertex(item, rng)
    x = start_pose(item, pin, rng, crumple=grasp_mode != "unfolding" and rng.random() < 0.5)
    x, n_frames, settled = _settle(item.cloth, x, pin, sim)
    if grasp_mode == "lowest":
        pin = int(np.argmin(x[:, 2]))
        x, more, settled = _settle(item.cloth, x, pin, sim)
        n_frames += more
    strain = edge_strain(item.cloth, x)
    return HungGarment(
        vertices_gripper_m=(x - x[pin]).astype(np.float32),
        faces=item.faces,
        class_name=item.class_name,
        item_seed=item.item_seed,
        grasp_mode=grasp_mode,
        config_seed=config_seed,
        grasp_vertex=pin,
        n_frames=n_frames,
        settled=settled,
        mean_stretch=float(np.mean(np.abs(strain))),
    )
