"""Shape families of everyday composite objects: instruments, tableware, plants, tools, screens."""

from __future__ import annotations

import numpy as np

from model_export.corpus.meshes import (
    Mesh,
    box,
    cylinder,
    extrude,
    lathe,
    merge,
    rod,
    rotation,
    sphere,
    transformed,
    tube,
)


def guitar(rng: np.random.Generator) -> Mesh:
    """Waisted (acoustic) or single-cut (electric) body, neck and headstock."""
    lower, upper = rng.uniform(0.3, 0.5), rng.uniform(0.2, 0.4)
    body_l = rng.uniform(0.8, 1.2)
    waist = rng.uniform(0.6, 0.9) * upper
    t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    y = body_l / 2 * np.sin(t)
    f = (y + body_l / 2) / body_l  # 0 at the bottom, 1 at the top
    half = np.interp(f, [0, 0.3, 0.55, 0.8, 1], [0.5 * lower, lower, waist, upper, 0.5 * upper])
    x = half * np.cos(t) * (1.0 if rng.random() < 0.6 else np.where(np.cos(t) > 0, 1, 0.8))
    depth = rng.uniform(0.05, 0.15)
    parts = [extrude(np.column_stack([x, y]), depth)]
    if rng.random() < 0.5:
        parts.append(cylinder(0.08, 0.01, center=(0, 0.1, depth)))
    neck = rng.uniform(0.8, 1.2) * body_l
    parts += [
        box((0.07, neck, 0.04), (0, body_l / 2 + neck / 2 - 0.05, depth * 0.7)),
        box((0.1, 0.2, 0.03), (0, body_l / 2 + neck + 0.05, depth * 0.6)),
    ]
    return merge(parts)


def teapot(rng: np.random.Generator) -> Mesh:
    """Squat round body, curved spout, loop handle, lid with a knob."""
    r, h = rng.uniform(0.4, 0.7), rng.uniform(0.4, 0.9)
    phi = np.linspace(-np.pi / 2, np.pi / 2, 14)
    body = lathe(r * np.cos(phi) + 0.02, h / 2 * (1 + np.sin(phi)))
    s = np.linspace(0, 1, 10)
    reach, rise = rng.uniform(0.3, 0.7), rng.uniform(0.2, 0.6)
    spout = np.stack([r * 0.8 + reach * s, 0 * s, h * 0.3 + rise * s**1.5], 1)
    parts = [body, tube(spout, np.linspace(0.08, 0.035, 10), segments=8)]
    a = np.linspace(-np.pi / 2, np.pi / 2, 12)
    loop = rng.uniform(0.15, 0.35)
    handle = np.stack([-r * 0.9 - loop * np.cos(a), 0 * a, h / 2 + h * 0.3 * np.sin(a)], 1)
    parts.append(tube(handle, 0.035, segments=8))
    if rng.random() < 0.8:
        parts += [
            lathe([r * 0.5, r * 0.3, 0.05], [h, h + 0.06, h + 0.08]),
            sphere(0.05, center=(0, 0, h + 0.12), segments=10),
        ]
    return merge(parts)


def tree(rng: np.random.Generator) -> Mesh:
    """Trunk with a conifer (stacked cones) or a deciduous crown (a cluster of blobs)."""
    trunk_h, trunk_r = rng.uniform(0.5, 2.0), rng.uniform(0.05, 0.15)
    parts = [cylinder(trunk_r, trunk_h, segments=10, center=(0, 0, trunk_h / 2))]
    if rng.random() < 0.5:
        n, crown_r = int(rng.integers(1, 5)), rng.uniform(0.4, 1.0)
        tier = rng.uniform(0.4, 0.9)
        for k in range(n):
            rk = crown_r * (1 - 0.18 * k)
            z = trunk_h * 0.8 + k * tier * 0.6
            parts.append(lathe([rk, 0.0], [z, z + tier], segments=16))
    else:
        n = int(rng.integers(1, 7))
        for _ in range(n):
            c = rng.normal(0, 0.3, 3) * (1, 1, 0.6) + (0, 0, trunk_h + 0.3)
            blob = sphere(1.0, segments=12)
            parts.append(transformed(blob, scale=rng.uniform(0.3, 0.7, 3), translation=c))
    return merge(parts)


def umbrella(rng: np.random.Generator) -> Mesh:
    """Open (shallow dome) or closed (slim cone) canopy on a shaft with a hook or straight grip."""
    shaft = rng.uniform(0.8, 1.5)
    ribs = int(rng.integers(6, 13))
    if rng.random() < 0.7:
        radius, sag = rng.uniform(0.5, 1.0), rng.uniform(0.15, 0.5)
        s = np.linspace(0, 1, 10)
        canopy = lathe(radius * s, shaft - sag * s**2, segments=ribs, caps=False)
    else:
        canopy = lathe([0.01, 0.08, 0.01], [shaft * 0.25, shaft * 0.35, shaft], segments=ribs)
    parts = [canopy, rod((0, 0, 0), (0, 0, shaft + 0.1), 0.015, segments=6)]
    if rng.random() < 0.6:
        a = np.linspace(0, np.pi, 10)
        hook_r = rng.uniform(0.05, 0.12)
        parts.append(
            tube(
                np.stack([hook_r - hook_r * np.cos(a), 0 * a, -hook_r * np.sin(a)], 1),
                0.02,
                segments=6,
            )
        )
    else:
        parts.append(cylinder(0.03, 0.15, segments=8, center=(0, 0, -0.05)))
    return merge(parts)


def dumbbell(rng: np.random.Generator) -> Mesh:
    """Bar with 1-4 plates a side (round or hexagonal), sometimes a long barbell."""
    bar = rng.uniform(0.3, 0.6) if rng.random() < 0.6 else rng.uniform(1.5, 2.5)
    parts = [rod((-bar / 2, 0, 0), (bar / 2, 0, 0), 0.02, segments=8)]
    n, plate_r = int(rng.integers(1, 5)), rng.uniform(0.1, 0.3) * min(bar, 1.0)
    sides = int(rng.choice([6, 24]))
    grip = rng.uniform(0.45, 0.75) * bar / 2
    for side in (-1, 1):
        for k in range(n):
            r = plate_r * (1 - 0.15 * k)
            p = transformed(
                cylinder(r, 0.04, segments=sides),
                rotation_matrix=rotation("y", np.pi / 2),
                translation=(side * (grip + 0.045 * k), 0, 0),
            )
            parts.append(p)
    return merge(parts)


def hammer(rng: np.random.Generator) -> Mesh:
    """Handle and a head: claw hammer, sledge, mallet or pick."""
    handle = rng.uniform(0.25, 0.9)
    parts = [rod((0, 0, 0), (0, 0, handle), rng.uniform(0.012, 0.03), segments=8)]
    head_l, head_r = rng.uniform(0.08, 0.35), rng.uniform(0.02, 0.06)
    kind = rng.integers(3)
    if kind == 0:
        parts.append(
            transformed(
                cylinder(head_r, head_l, segments=12),
                rotation_matrix=rotation("y", np.pi / 2),
                translation=(0, 0, handle),
            )
        )
    elif kind == 1:
        parts.append(box((head_l, head_r * 1.5, head_r * 2), (0, 0, handle)))
    else:
        s = np.linspace(-1, 1, 9)
        parts.append(
            tube(
                np.stack([head_l * s, 0 * s, handle - 0.3 * head_l * s**2], 1),
                head_r * (1 - 0.8 * np.abs(s)) + 0.005,
                segments=8,
            )
        )
    if kind != 2 and rng.random() < 0.5:
        a = np.linspace(0, np.pi / 2, 6)
        claw = np.stack([-head_l / 2 - 0.06 * np.sin(a), 0 * a, handle - 0.06 * (1 - np.cos(a))], 1)
        parts.append(tube(claw, head_r * 0.6, segments=6))
    return merge(parts)


def monitor(rng: np.random.Generator) -> Mesh:
    """Flat screen (landscape or portrait) on a neck and base, or wall-mounted, or a CRT box."""
    w = rng.uniform(0.5, 1.2)
    h = w * rng.uniform(0.5, 0.8) if rng.random() < 0.85 else w * rng.uniform(1.2, 1.6)
    neck = rng.uniform(0.0, 0.4)
    crt = rng.random() < 0.2
    depth = rng.uniform(0.3, 0.6) * w if crt else rng.uniform(0.02, 0.06)
    parts = [box((w, depth, h), (0, 0, neck + h / 2 + 0.02))]
    if neck > 0.05:
        parts += [
            box((0.06, 0.04, neck + h / 3), (0, depth / 2 + 0.03, (neck + h / 3) / 2)),
            box((w * rng.uniform(0.3, 0.6), 0.25, 0.02), (0, depth / 2, 0.01)),
        ]
    if rng.random() < 0.3:
        parts.append(box((w * 0.9, 0.01, h * 0.9), (0, -depth / 2, neck + h / 2 + 0.02)))
    return merge(parts)


FAMILIES = {
    "guitar": guitar,
    "teapot": teapot,
    "tree": tree,
    "umbrella": umbrella,
    "dumbbell": dumbbell,
    "hammer": hammer,
    "monitor": monitor,
}
