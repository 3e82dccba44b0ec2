"""Shape families built mostly as surfaces of revolution: vessels, lamps, bells, chess pieces."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import PchipInterpolator

from model_export.corpus.meshes import Mesh, cylinder, lathe, merge, rotation, transformed, tube


def _smooth_profile(
    heights: list[float], radii: list[float], n: int = 24
) -> tuple[np.ndarray, np.ndarray]:
    """Monotone-cubic interpolation of a radius-over-height control polygon."""
    z = np.linspace(heights[0], heights[-1], n)
    return np.maximum(PchipInterpolator(heights, radii)(z), 1e-3), z


def _walled(r: np.ndarray, z: np.ndarray, thickness: float, floor: float) -> tuple:
    """Fold an outer profile back inside itself: a vessel wall with a thickness and a floor."""
    inner_r = np.maximum(r - thickness, 1e-3)[::-1]
    inner_z = np.maximum(z[::-1], z[0] + floor)
    return np.concatenate([r, inner_r]), np.concatenate([z, inner_z])


def _handle(rng: np.random.Generator, x: float, z_low: float, z_high: float, t: float) -> Mesh:
    """A loop handle in the xz-plane sticking out of a wall at radius ``x``."""
    reach = rng.uniform(0.25, 0.6) * (z_high - z_low)
    s = np.linspace(0.0, np.pi, 16)
    path = np.stack(
        [
            x + reach * np.sin(s),
            np.zeros_like(s),
            (z_low + z_high) / 2 + (z_high - z_low) / 2 * np.cos(s),
        ],
        axis=1,
    )
    return tube(path, t, segments=8)


def vase(rng: np.random.Generator) -> Mesh:
    """Tall vessel with a belly, a neck and a flared lip, open at the top."""
    h = rng.uniform(1.0, 2.5)
    base, belly, neck = rng.uniform(0.2, 0.5), rng.uniform(0.4, 0.8), rng.uniform(0.1, 0.35)
    lip = neck * rng.uniform(1.0, 2.2)
    zb = rng.uniform(0.25, 0.6) * h
    zn = rng.uniform(max(zb + 0.1, 0.65 * h), 0.9 * h)
    r, z = _smooth_profile([0, zb, zn, h], [base, belly, neck, lip])
    r, z = _walled(r, z, rng.uniform(0.01, 0.05), 0.05)
    return transformed(lathe(r, z, caps=False), scale=(1, rng.uniform(0.7, 1.0), 1))


def bottle(rng: np.random.Generator) -> Mesh:
    """Cylindrical body, shoulder, long neck and an optional cap."""
    body_r, body_h = rng.uniform(0.2, 0.5), rng.uniform(0.6, 1.8)
    shoulder, neck_r = rng.uniform(0.1, 0.5), rng.uniform(0.06, 0.4) * body_r + 0.04
    neck_h = rng.uniform(0.15, 0.6)
    r, z = _smooth_profile(
        [0, 0.05, body_h, body_h + shoulder, body_h + shoulder + neck_h],
        [body_r * 0.95, body_r, body_r, neck_r, neck_r],
    )
    parts = [lathe(r, z)]
    if rng.random() < 0.7:
        top = z[-1]
        parts.append(cylinder(neck_r * 1.15, 0.08, center=(0, 0, top + 0.04)))
    return transformed(merge(parts), scale=(1, rng.uniform(0.6, 1.0), 1))


def bowl(rng: np.random.Generator) -> Mesh:
    """Open hemispherical-to-conical bowl with an inner wall (a thickness) and an optional foot."""
    radius, depth = rng.uniform(0.6, 1.2), rng.uniform(0.2, 0.7)
    power = rng.uniform(0.4, 1.6)
    s = np.linspace(0.0, 1.0, 20)
    r = radius * (0.15 + 0.85 * s**power)
    z = depth * s ** rng.uniform(1.2, 2.5) if power > 1 else depth * s**2
    r, z = _walled(r, z, rng.uniform(0.02, 0.1) * radius, rng.uniform(0.02, 0.06))
    parts = [lathe(r, z, caps=True)]
    if rng.random() < 0.5:
        parts.append(lathe([0.3 * radius, 0.35 * radius], [-0.06, 0.0], caps=False))
    return merge(parts)


def cup(rng: np.random.Generator) -> Mesh:
    """Tea cup or mug: a walled vessel with a loop handle and sometimes a saucer."""
    h, top_r = rng.uniform(0.5, 1.2), rng.uniform(0.3, 0.55)
    bottom_r = top_r * rng.uniform(0.6, 1.0)
    r, z = _smooth_profile([0, h / 2, h], [bottom_r, (bottom_r + top_r) / 2 * 1.05, top_r], 12)
    r, z = _walled(r, z, rng.uniform(0.02, 0.06), 0.05)
    parts = [lathe(r, z), _handle(rng, float(r[6]) - 0.02, 0.2 * h, 0.8 * h, 0.04)]
    if rng.random() < 0.4:
        saucer = top_r * rng.uniform(1.6, 2.2)
        parts.append(lathe([saucer * 0.5, saucer, saucer], [-0.03, 0.02, -0.02], caps=True))
    return merge(parts)


def lamp(rng: np.random.Generator) -> Mesh:
    """Table or floor lamp: a base, a stem and a shade (cone, drum or dome)."""
    stem_h = rng.uniform(0.6, 3.0)
    base_r = rng.uniform(0.2, 0.5)
    parts = [
        lathe([base_r, base_r * 0.8], [0, rng.uniform(0.04, 0.15)]),
        cylinder(rng.uniform(0.02, 0.05), stem_h, segments=10, center=(0, 0, stem_h / 2)),
    ]
    shade_h, shade_bottom = rng.uniform(0.3, 0.8), rng.uniform(0.3, 0.8)
    kind = rng.integers(3)
    sr: list[float] | np.ndarray
    sz: list[float] | np.ndarray
    if kind == 0:
        sr, sz = [shade_bottom, shade_bottom * rng.uniform(0.4, 0.8)], [0, shade_h]
    elif kind == 1:
        sr, sz = [shade_bottom, shade_bottom], [0, shade_h]
    else:
        phi = np.linspace(0, np.pi / 2, 10)
        sr, sz = shade_bottom * np.cos(phi), shade_h * np.sin(phi)
    shade = lathe(sr, sz, caps=False)
    parts.append(transformed(shade, translation=(0, 0, stem_h - 0.3 * shade_h)))
    return merge(parts)


def goblet(rng: np.random.Generator) -> Mesh:
    """Drinking vessel on a stem and a foot, sometimes with a knot in the stem."""
    foot_r, stem_h = rng.uniform(0.25, 0.5), rng.uniform(0.3, 1.2)
    cup_h, cup_r = rng.uniform(0.3, 0.9), rng.uniform(0.25, 0.55)
    shape = rng.uniform(0.2, 1.2)
    s = np.linspace(0.0, 1.0, 14)
    r = 0.03 + cup_r * np.sin(s * np.pi / 2) ** shape
    r, z = _walled(r, stem_h + cup_h * s, 0.02, 0.03)
    parts = [
        lathe([foot_r, foot_r * 0.9, 0.04], [0, 0.03, 0.08]),
        lathe(r, z, caps=False),
        cylinder(0.035, stem_h, segments=10, center=(0, 0, stem_h / 2)),
    ]
    if rng.random() < 0.5:
        knot = rng.uniform(0.06, 0.12)
        parts.append(
            lathe(
                knot * np.sin(np.linspace(0, np.pi, 8)),
                stem_h * rng.uniform(0.3, 0.7) + knot * np.linspace(-1, 1, 8),
            )
        )
    return merge(parts)


def pot(rng: np.random.Generator) -> Mesh:
    """Cooking pot or saucepan: walled cylinder, optional lid, two side handles or a long one."""
    radius, h = rng.uniform(0.4, 0.9), rng.uniform(0.3, 0.9)
    r, z = _walled(
        np.array([radius * 0.95, radius, radius]),
        np.array([0, 0.05, h]),
        rng.uniform(0.02, 0.05),
        0.03,
    )
    parts = [lathe(r, z)]
    if rng.random() < 0.6:
        dome = rng.uniform(0.02, 0.2)
        parts.append(
            lathe(
                [radius * 1.02, radius * 0.6, 0.08, 0.08],
                [h, h + dome * 0.7, h + dome, h + dome + 0.06],
            )
        )
    if rng.random() < 0.5:
        length = rng.uniform(0.6, 1.2) * radius
        parts.append(tube([[radius, 0, 0.8 * h], [radius + length, 0, 0.9 * h]], 0.04))
    else:
        for side in (1, -1):
            handle = _handle(rng, radius - 0.02, 0.6 * h, 0.9 * h, 0.03)
            parts.append(transformed(handle, scale=(side, 1, 1)))
    return merge(parts)


def bell(rng: np.random.Generator) -> Mesh:
    """Church or hand bell: a flared shell with a top loop or a handle, sometimes a clapper."""
    h, mouth = rng.uniform(0.6, 1.4), rng.uniform(0.4, 0.9)
    shoulder = mouth * rng.uniform(0.35, 0.65)
    r, z = _smooth_profile([0, 0.15 * h, 0.6 * h, h], [mouth, mouth * 0.75, shoulder, 0.03])
    r, z = _walled(r, z, 0.03, 0.0)
    parts = [lathe(r, z, caps=False)]
    if rng.random() < 0.5:
        s = np.linspace(0, 2 * np.pi, 20)
        loop_r = rng.uniform(0.06, 0.15)
        parts.append(
            tube(
                np.stack([loop_r * np.cos(s), 0 * s, h + loop_r + loop_r * np.sin(s)], 1),
                0.025,
                closed=True,
                segments=8,
            )
        )
    else:
        parts.append(cylinder(0.05, rng.uniform(0.3, 0.8), segments=10, center=(0, 0, h + 0.2)))
    if rng.random() < 0.5:
        parts.append(tube([[0, 0, 0.8 * h], [0, 0, -0.1 * h]], 0.03))
    return merge(parts)


def chess_piece(rng: np.random.Generator) -> Mesh:
    """Turned piece: a stepped base, a waisted column and a ball, crown or crenellated top."""
    h, base = rng.uniform(0.8, 1.6), rng.uniform(0.3, 0.5)
    waist = base * rng.uniform(0.3, 0.6)
    r, z = _smooth_profile(
        [0, 0.1 * h, 0.2 * h, 0.7 * h, 0.78 * h],
        [base, base * 0.85, waist * 1.3, waist, waist * 1.8],
    )
    parts = [lathe(r, z)]
    top = rng.integers(3)
    if top == 0:
        ball = rng.uniform(0.5, 1.0) * waist * 1.5
        phi = np.linspace(-np.pi / 2, np.pi / 2, 10)
        parts.append(lathe(ball * np.cos(phi), 0.78 * h + ball * (1 + np.sin(phi)), caps=False))
    elif top == 1:
        parts.append(lathe([waist * 1.8, waist * 1.4, 0.01], [0.78 * h, 0.95 * h, 1.15 * h]))
    else:
        teeth = int(rng.integers(4, 7))
        for k in range(teeth):
            tooth = cylinder(
                0.12 * waist * 2, 0.1 * h, segments=6, center=(1.5 * waist, 0, 0.83 * h)
            )
            parts.append(transformed(tooth, rotation_matrix=rotation("z", 2 * np.pi * k / teeth)))
    return transformed(merge(parts), scale=(1, 1, rng.uniform(0.8, 1.3)))


FAMILIES = {
    "vase": vase,
    "bottle": bottle,
    "bowl": bowl,
    "cup": cup,
    "lamp": lamp,
    "goblet": goblet,
    "pot": pot,
    "bell": bell,
    "chess_piece": chess_piece,
}
