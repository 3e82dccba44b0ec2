"""Parametric sewing patterns: one flat outline per garment class, sampled from a seed.

The outline lives in the pattern plane: ``u`` to the garment's left-right (metres), ``v`` up
(metres), the hem at ``v = 0``. Each polygon edge is either a ``"seam"`` (sewn to the other
panel) or the name of an opening (``"waist"``, ``"leg_left"``, ``"neck"``, ...), which stays open.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SEAM = "seam"


@dataclass(frozen=True)
class Fabric:
    """Material of one item.

    ``bending_compliance_m_per_n`` is the XPBD compliance of the cross-edge bending constraints;
    larger is floppier.
    """

    bending_compliance_m_per_n: float
    density_kg_per_m2: float
    friction: float


@dataclass(frozen=True, eq=False)
class Pattern:
    """Flat outline of one panel (front and back share it; a towel has one panel).

    Attributes
    ----------
    outline_m : (K, 2) float64, metres, pattern plane, counter-clockwise, not closed.
    edge_kinds : K names; edge k runs from corner k to corner k+1 (mod K).
    corners : landmark name -> corner index into ``outline_m``.
    two_panels : sewn front and back (garments) or a single sheet (towel).
    placket_half_width_m : stiffer button strip ``|u| <`` this on the front panel (shirts).
    collar_band_m : stiffer band within this distance of the neck opening (shirts).
    """

    class_name: str
    outline_m: np.ndarray
    edge_kinds: tuple[str, ...]
    corners: dict[str, int]
    two_panels: bool
    placket_half_width_m: float = 0.0
    collar_band_m: float = 0.0

    def size_m(self) -> tuple[float, float]:
        """(width, height) of the outline's bounding box, metres."""
        ext = self.outline_m.max(axis=0) - self.outline_m.min(axis=0)
        return float(ext[0]), float(ext[1])


Range = tuple[float, float]


@dataclass(frozen=True)
class PatternRanges:
    """The drawn sizes and styles of every class, metres. The defaults are the product's
    original generator (the replicas of the paper's datasets are made with them); `WIDE` is the
    domain-randomised one (children's to XXL, fitted to oversized, more styles)."""

    pants_length: Range = (0.9, 1.1)
    pants_rise: Range = (0.25, 0.32)
    pants_hem_width: Range = (0.16, 0.22)
    pants_hip_flare: Range = (1.04, 1.12)
    pants_outer_scale: Range = (0.88, 1.0)
    shorts_length: Range = (0.35, 0.55)
    shorts_rise: Range = (0.22, 0.3)
    shorts_hem_width: Range = (0.24, 0.3)
    shorts_hip_flare: Range = (1.04, 1.1)
    shorts_outer_scale: Range = (1.0, 1.08)
    waist_width: Range = (0.36, 0.46)
    shirt_body_length: Range = (0.7, 0.85)
    tshirt_body_length: Range = (0.62, 0.78)
    shirt_body_width: Range = (0.5, 0.62)
    tshirt_body_width: Range = (0.46, 0.58)
    armhole: Range = (0.21, 0.26)
    neck_half_width: Range = (0.075, 0.1)
    shirt_neck_depth: Range = (0.04, 0.06)
    tshirt_neck_depth: Range = (0.06, 0.1)
    shirt_sleeve: Range = (0.45, 0.55)  # underarm seam length
    tshirt_sleeve: Range = (0.05, 0.12)
    shirt_cuff: Range = (0.09, 0.12)
    tshirt_cuff: Range = (0.11, 0.15)
    v_neck_probability: float = 0.0  # T-shirts only; 0 draws nothing
    towel_width: Range = (0.3, 0.7)
    towel_long_side: Range | None = None  # set: long side and aspect drawn instead of width
    towel_aspect: Range = (1.0, 3.0)


WIDE = PatternRanges(
    pants_length=(0.6, 1.2), pants_rise=(0.2, 0.36), pants_hem_width=(0.12, 0.3),
    pants_hip_flare=(1.0, 1.16), pants_outer_scale=(0.8, 1.05),
    shorts_length=(0.2, 0.6), shorts_rise=(0.16, 0.32), shorts_hem_width=(0.2, 0.36),
    shorts_hip_flare=(1.0, 1.14), shorts_outer_scale=(0.95, 1.12),
    waist_width=(0.26, 0.56),
    shirt_body_length=(0.55, 1.0), tshirt_body_length=(0.45, 0.95),
    shirt_body_width=(0.38, 0.75), tshirt_body_width=(0.34, 0.75), armhole=(0.15, 0.3),
    neck_half_width=(0.06, 0.12), shirt_neck_depth=(0.03, 0.07), tshirt_neck_depth=(0.04, 0.2),
    shirt_sleeve=(0.3, 0.62), tshirt_sleeve=(0.03, 0.3), shirt_cuff=(0.07, 0.14),
    tshirt_cuff=(0.09, 0.2), v_neck_probability=0.4,
    towel_long_side=(0.3, 1.5), towel_aspect=(1.0, 3.0),
)  # fmt: skip


def _assemble(class_name: str, named: list[tuple[str, np.ndarray, str]], **kw) -> Pattern:
    """Build a Pattern from (corner name, point, kind of the edge leaving it) in CCW order."""
    outline = np.array([p for _, p, _ in named], dtype=np.float64)
    kinds = tuple(k for _, _, k in named)
    corners = {n: i for i, (n, _, _) in enumerate(named) if n}
    return Pattern(class_name, outline, kinds, corners, **kw)


def _lower_garment(rng: np.random.Generator, class_name: str, r: PatternRanges) -> Pattern:
    if class_name == "pants":
        length = rng.uniform(*r.pants_length)
        rise = rng.uniform(*r.pants_rise)
        hem_w = rng.uniform(*r.pants_hem_width)
        hip_flare = rng.uniform(*r.pants_hip_flare)
        outer_scale = rng.uniform(*r.pants_outer_scale)
    else:
        length = rng.uniform(*r.shorts_length)
        rise_hi = min(r.shorts_rise[1], length - 0.1)
        rise = rng.uniform(min(r.shorts_rise[0], rise_hi - 0.02), rise_hi)
        hem_w = rng.uniform(*r.shorts_hem_width)
        hip_flare = rng.uniform(*r.shorts_hip_flare)
        outer_scale = rng.uniform(*r.shorts_outer_scale)
    waist_w = rng.uniform(*r.waist_width)
    hip_half = 0.5 * waist_w * hip_flare
    hip_v = length - min(0.18, 0.7 * rise)
    hem_outer = hip_half * outer_scale
    crotch_half = rng.uniform(0.02, 0.03)
    hem_inner = max(hem_outer - hem_w, crotch_half + 0.02)
    crotch_v = length - rise

    def P(u: float, v: float) -> np.ndarray:
        return np.array([u, v])

    named = [
        ("waist_left", P(-waist_w / 2, length), SEAM),
        ("hip_left", P(-hip_half, hip_v), SEAM),
        ("leg_left_outer", P(-hem_outer, 0.0), "leg_left"),
        ("leg_left_inner", P(-hem_inner, 0.0), SEAM),
        ("crotch_left", P(-crotch_half, crotch_v), SEAM),
        ("crotch_right", P(crotch_half, crotch_v), SEAM),
        ("leg_right_inner", P(hem_inner, 0.0), "leg_right"),
        ("leg_right_outer", P(hem_outer, 0.0), SEAM),
        ("hip_right", P(hip_half, hip_v), SEAM),
        ("waist_right", P(waist_w / 2, length), "waist"),
    ]
    return _assemble(class_name, named, two_panels=True)


def _upper_garment(rng: np.random.Generator, class_name: str, r: PatternRanges) -> Pattern:
    shirt = class_name == "shirt"
    body_len = rng.uniform(*(r.shirt_body_length if shirt else r.tshirt_body_length))
    body_w = rng.uniform(*(r.shirt_body_width if shirt else r.tshirt_body_width))
    armhole = min(rng.uniform(*r.armhole), 0.45 * body_len)
    shoulder_half = 0.5 * body_w * rng.uniform(0.86, 0.98)
    shoulder_drop = rng.uniform(0.03, 0.06)
    neck_half = min(rng.uniform(*r.neck_half_width), 0.8 * shoulder_half)
    neck_depth = rng.uniform(*(r.shirt_neck_depth if shirt else r.tshirt_neck_depth))
    neck_depth = min(neck_depth, body_len - armhole - 0.05)
    angle = np.deg2rad(rng.uniform(30.0, 50.0))
    underarm_len = rng.uniform(*(r.shirt_sleeve if shirt else r.tshirt_sleeve))
    cuff_w = rng.uniform(*(r.shirt_cuff if shirt else r.tshirt_cuff))
    v_neck = not shirt and r.v_neck_probability > 0 and rng.random() < r.v_neck_probability

    direction = np.array([np.cos(angle), -np.sin(angle)])
    inward = np.array([-np.sin(angle), -np.cos(angle)])
    shoulder = np.array([shoulder_half, body_len - shoulder_drop])
    armpit = np.array([0.5 * body_w, body_len - armhole])
    # Sampling the underarm seam (not the top) keeps short sleeves outside the body.
    cuff_bottom = armpit + underarm_len * direction
    cuff_top = cuff_bottom - cuff_w * inward

    def mirror(p: np.ndarray) -> np.ndarray:
        return np.array([-p[0], p[1]])

    neck_t = np.linspace(0.0, np.pi, 7)[1:-1]
    if v_neck:  # straight sides down to a point
        neck_pts = [np.array([neck_half * np.cos(t), body_len - neck_depth * (1 - abs(np.cos(t)))])
                    for t in neck_t]  # fmt: skip
    else:
        neck_pts = [
            np.array([neck_half * np.cos(t), body_len - neck_depth * np.sin(t)]) for t in neck_t
        ]
    named = [
        ("hem_left", np.array([-0.5 * body_w, 0.0]), "hem"),
        ("hem_right", np.array([0.5 * body_w, 0.0]), SEAM),
        ("armpit_right", armpit, SEAM),
        ("sleeve_right_bottom", cuff_bottom, "sleeve_right"),
        ("sleeve_right_top", cuff_top, SEAM),
        ("shoulder_right", shoulder, SEAM),
        ("neck_right", np.array([neck_half, body_len]), "neck"),
        *[("", p, "neck") for p in neck_pts],
        ("neck_left", np.array([-neck_half, body_len]), SEAM),
        ("shoulder_left", mirror(shoulder), SEAM),
        ("sleeve_left_top", mirror(cuff_top), "sleeve_left"),
        ("sleeve_left_bottom", mirror(cuff_bottom), SEAM),
        ("armpit_left", mirror(armpit), SEAM),
    ]
    extra = {"placket_half_width_m": 0.015, "collar_band_m": 0.035} if shirt else {}
    return _assemble(class_name, named, two_panels=True, **extra)


def _towel(rng: np.random.Generator, r: PatternRanges) -> Pattern:
    if r.towel_long_side is None:
        width = rng.uniform(*r.towel_width)
        length = rng.uniform(max(0.5, 1.3 * width), min(1.4, 2.2 * width))
    else:
        length = rng.uniform(*r.towel_long_side)
        width = length / rng.uniform(*r.towel_aspect)
    named = [
        ("corner_0", np.array([-width / 2, 0.0]), "hem"),
        ("corner_1", np.array([width / 2, 0.0]), "hem"),
        ("corner_2", np.array([width / 2, length]), "hem"),
        ("corner_3", np.array([-width / 2, length]), "hem"),
    ]
    return _assemble("towel", named, two_panels=False)


def sample_pattern(
    class_name: str, rng: np.random.Generator, ranges: PatternRanges = PatternRanges()
) -> Pattern:
    """Draw one outline of ``class_name`` with random sizes and proportions."""
    if class_name in ("pants", "shorts"):
        return _lower_garment(rng, class_name, ranges)
    if class_name in ("shirt", "tshirt"):
        return _upper_garment(rng, class_name, ranges)
    if class_name == "towel":
        return _towel(rng, ranges)
    raise ValueError(f"unknown garment class {class_name!r}")


def sample_fabric(class_name: str, rng: np.random.Generator, wide: bool = False) -> Fabric:
    """Draw a fabric: denim-ish pants are heavier and stiffer than T-shirt jersey.

    ``wide`` widens every class's range (domain randomisation): bending compliance by half a
    decade each way (100x within a class, about 600x over all), density x0.7-1.4, friction
    0.2-0.8."""
    density = {
        "pants": (0.28, 0.45),
        "shorts": (0.25, 0.42),
        "shirt": (0.11, 0.18),
        "tshirt": (0.14, 0.22),
        "towel": (0.35, 0.55),
    }[class_name]
    log_compliance = {
        "pants": (-1.5, -0.5),
        "shorts": (-1.5, -0.5),
        "shirt": (-1.0, 0.0),
        "tshirt": (-0.7, 0.3),
        "towel": (-1.2, -0.2),
    }[class_name]
    friction = (0.3, 0.6)
    if wide:
        log_compliance = (log_compliance[0] - 0.5, log_compliance[1] + 0.5)
        density = (0.7 * density[0], 1.4 * density[1])
        friction = (0.2, 0.8)
    return Fabric(
        bending_compliance_m_per_n=float(10.0 ** rng.uniform(*log_compliance)),
        density_kg_per_m2=float(rng.uniform(*density)),
        friction=float(rng.uniform(*friction)),
    )
