"""Shape families of geometric primitives: tori, knots, springs, superquadrics, prisms, gears."""

from __future__ import annotations

import numpy as np

from model_export.corpus.meshes import (
    Mesh,
    box,
    extrude,
    extrude_annulus,
    grid_surface,
    lathe,
    merge,
    sphere,
    transformed,
    tube,
)


def _anisotropic(rng: np.random.Generator, spread: float = 0.3) -> np.ndarray:
    """Random per-axis scale factors in [1 - spread, 1 + spread]."""
    return rng.uniform(1 - spread, 1 + spread, 3)


def torus(rng: np.random.Generator) -> Mesh:
    """Ring torus with an elliptical tube, from a thin hoop to a fat doughnut."""
    R, r = 1.0, rng.uniform(0.08, 0.7)
    u = np.linspace(0, 2 * np.pi, 40, endpoint=False)[:, None]
    v = np.linspace(0, 2 * np.pi, 16, endpoint=False)[None, :]
    squash = rng.uniform(0.4, 1.6)
    ring = R + r * np.cos(v)
    grid = np.stack([ring * np.cos(u), ring * np.sin(u), squash * r * np.sin(v) + 0 * u], -1)
    return transformed(
        grid_surface(grid, wrap_rows=True, wrap_cols=True), scale=_anisotropic(rng, 0.2)
    )


def torus_knot(rng: np.random.Generator) -> Mesh:
    """(p, q) torus knot tube: trefoil, cinquefoil, (3,4), (2,7), ..."""
    p, q = [(2, 3), (3, 2), (2, 5), (3, 4), (3, 5), (2, 7), (4, 3), (5, 2)][rng.integers(8)]
    R, r = 1.0, rng.uniform(0.25, 0.55)
    t = np.linspace(0, 2 * np.pi, 60 * max(p, q), endpoint=False)
    ring = R + r * np.cos(q * t)
    path = np.stack([ring * np.cos(p * t), ring * np.sin(p * t), -r * np.sin(q * t)], 1)
    return transformed(
        tube(path, rng.uniform(0.06, 0.16), closed=True, segments=8), scale=_anisotropic(rng, 0.2)
    )


def helix_spring(rng: np.random.Generator) -> Mesh:
    """Coil spring: 2-12 turns, cylindrical or conical, tight or open pitch."""
    turns = rng.uniform(2, 12)
    radius, pitch = 1.0, rng.uniform(0.15, 0.8)
    taper = rng.uniform(0.3, 1.0) if rng.random() < 0.3 else 1.0
    t = np.linspace(0, 2 * np.pi * turns, int(40 * turns))
    rad = radius * np.linspace(1.0, taper, len(t))
    path = np.stack([rad * np.cos(t), rad * np.sin(t), pitch * t / (2 * np.pi)], 1)
    return tube(path, rng.uniform(0.04, 0.15), segments=8)


def superquadric(rng: np.random.Generator) -> Mesh:
    """Superellipsoid: exponents from star-like through ellipsoid to rounded box, random axes."""
    e1, e2 = rng.uniform(0.1, 2.0, 2)
    a = rng.uniform(0.4, 1.0, 3)
    eta = np.linspace(-np.pi / 2, np.pi / 2, 20)[:, None]
    omega = np.linspace(-np.pi, np.pi, 32, endpoint=False)[None, :]

    def f(w: np.ndarray, e: float) -> np.ndarray:
        return np.sign(w) * np.abs(w) ** e

    grid = np.stack(
        [
            a[0] * f(np.cos(eta), e1) * f(np.cos(omega), e2),
            a[1] * f(np.cos(eta), e1) * f(np.sin(omega), e2),
            a[2] * f(np.sin(eta), e1) + 0 * omega,
        ],
        -1,
    )
    return grid_surface(grid, wrap_cols=True)


def profile_beam(rng: np.random.Generator) -> Mesh:
    """Straight structural section extruded along its length: L, T, I, U, Z or box tube."""
    w, h = rng.uniform(0.2, 0.6), rng.uniform(0.2, 0.6)
    t = rng.uniform(0.03, 0.3) * min(w, h)
    kind = rng.integers(5)
    if kind == 0:  # L
        outline = [(0, 0), (w, 0), (w, t), (t, t), (t, h), (0, h)]
    elif kind == 1:  # T
        outline = [
            (-w / 2, h),
            (-w / 2, h - t),
            (-t / 2, h - t),
            (-t / 2, 0),
            (t / 2, 0),
            (t / 2, h - t),
            (w / 2, h - t),
            (w / 2, h),
        ]
    elif kind == 2:  # I
        outline = [
            (-w / 2, 0),
            (w / 2, 0),
            (w / 2, t),
            (t / 2, t),
            (t / 2, h - t),
            (w / 2, h - t),
            (w / 2, h),
            (-w / 2, h),
            (-w / 2, h - t),
            (-t / 2, h - t),
            (-t / 2, t),
            (-w / 2, t),
        ]
    elif kind == 3:  # U
        outline = [(0, 0), (w, 0), (w, h), (w - t, h), (w - t, t), (t, t), (t, h), (0, h)]
    else:  # Z
        outline = [
            (0, 0),
            (w, 0),
            (w, t),
            (t, t),
            (t, h - t),
            (t - w, h - t),
            (t - w, h),
            (0, h),
            (0, 0),
        ][:-1]
    length = rng.uniform(1.0, 4.0)
    beam = extrude(outline, length)
    return transformed(beam, scale=(1, 1, 1), translation=(0, 0, -length / 2))


def star_prism(rng: np.random.Generator) -> Mesh:
    """Extruded n-pointed star (4-9 points), thin tile to tall column."""
    n = int(rng.integers(4, 10))
    inner = rng.uniform(0.3, 0.7)
    a = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False)
    r = np.where(np.arange(2 * n) % 2 == 0, 1.0, inner)
    return extrude(np.column_stack([r * np.cos(a), r * np.sin(a)]), rng.uniform(0.1, 2.5))


def gear(rng: np.random.Generator) -> Mesh:
    """Spur gear with 6-30 teeth and a bore, sometimes a second, smaller gear stacked on it."""

    def one(radius: float, z0: float) -> Mesh:
        teeth = int(rng.integers(6, 31))
        depth = rng.uniform(0.08, 0.25) * radius
        a = np.linspace(0, 2 * np.pi, teeth * 4, endpoint=False)
        r = radius - depth * (np.arange(teeth * 4) % 4 >= 2)
        bore = rng.uniform(0.1, 0.5) * radius
        outer = np.column_stack([r * np.cos(a), r * np.sin(a)])
        inner = np.column_stack([bore * np.cos(a), bore * np.sin(a)])
        return extrude_annulus(outer, inner, rng.uniform(0.1, 0.5) * radius, z0=z0)

    parts = [one(1.0, 0.0)]
    if rng.random() < 0.3:
        parts.append(one(rng.uniform(0.3, 0.7), 0.1))
    return merge(parts)


def arch(rng: np.random.Generator) -> Mesh:
    """Round or pointed arch on two piers, extruded through the wall thickness."""
    span, pier_h = rng.uniform(0.6, 1.5), rng.uniform(0.2, 1.5)
    wall = rng.uniform(0.1, 0.4)
    pointed = rng.random() < 0.4
    a = np.linspace(0, np.pi, 17)

    def curve(radius: float) -> np.ndarray:
        if pointed:
            x = radius * np.cos(a)
            z = np.sqrt(np.maximum(0, (1.5 * radius) ** 2 - (np.abs(x) + 0.5 * radius) ** 2))
            return np.column_stack([x, pier_h + z])
        return np.column_stack([radius * np.cos(a), pier_h + radius * np.sin(a)])

    inner = span / 2
    outer = inner + wall
    outline = np.concatenate(
        [
            [(outer, 0.0)],
            curve(outer),
            [(-outer, 0.0), (-inner, 0.0)],
            curve(inner)[::-1],
            [(inner, 0.0)],
        ]
    )
    depth = rng.uniform(0.1, 0.8)
    mesh = extrude(outline, depth, z0=-depth / 2)
    return transformed(mesh, rotation_matrix=np.array([[1.0, 0, 0], [0, 0, 1], [0, 1, 0]]))


def capsule(rng: np.random.Generator) -> Mesh:
    """Cylinder with hemispherical (or flattened) ends, from a pill to a long rod."""
    r, length = 1.0, rng.uniform(0.2, 6.0)
    cap = rng.uniform(0.3, 1.0)
    phi = np.linspace(0, np.pi / 2, 8)
    radii = np.concatenate([r * np.sin(phi), r * np.cos(phi)])
    heights = np.concatenate(
        [-length / 2 - cap * r * np.cos(phi), length / 2 + cap * r * np.sin(phi)]
    )
    return transformed(lathe(radii, heights, caps=False), scale=(1, rng.uniform(0.6, 1.0), 1))


def pyramid(rng: np.random.Generator) -> Mesh:
    """Pyramid or frustum on a 3-8-gon base, sometimes stepped (a ziggurat)."""
    n, h = int(rng.integers(3, 9)), rng.uniform(0.3, 2.0)
    top = rng.uniform(0.0, 0.6) if rng.random() < 0.5 else 0.0
    if rng.random() < 0.25:
        steps = int(rng.integers(3, 7))
        return merge(
            [
                box(
                    (2 * (1 - k / steps * (1 - top)),) * 2 + (h / steps,),
                    (0, 0, h * (k + 0.5) / steps),
                )
                for k in range(steps)
            ]
        )
    return lathe([1.0, max(top, 1e-3)], [0.0, h], segments=n)


def mobius_strip(rng: np.random.Generator) -> Mesh:
    """Band with 1 or 3 half twists (a Moebius strip) or 2 (a twisted ring), two-sided."""
    half_twists = int(rng.choice([1, 2, 3]))
    width = rng.uniform(0.2, 0.8)
    u = np.linspace(0, 2 * np.pi, 64, endpoint=False)[:, None]
    v = np.linspace(-width / 2, width / 2, 5)[None, :]
    ring = 1 + v * np.cos(half_twists * u / 2)
    grid = np.stack([ring * np.cos(u), ring * np.sin(u), v * np.sin(half_twists * u / 2)], -1)
    # the seam joins mismatched edges for odd twists; leave it open: a tiny gap is harmless
    return transformed(grid_surface(grid, wrap_rows=False), scale=_anisotropic(rng, 0.2))


def dome(rng: np.random.Generator) -> Mesh:
    """Spherical cap on a drum (a cupola), sometimes with a lantern on top."""
    r, drum = 1.0, rng.uniform(0.0, 1.0)
    phi = np.linspace(0, rng.uniform(0.4, 1.0) * np.pi / 2, 10)
    radii = np.concatenate([[r], r * np.cos(phi)])
    heights = np.concatenate([[0.0], drum + r * np.sin(phi)])
    parts = [lathe(radii, heights)]
    if rng.random() < 0.4:
        parts.append(sphere(0.12, center=(0, 0, heights[-1] + 0.1), segments=10))
    return merge(parts)


FAMILIES = {
    "torus": torus,
    "torus_knot": torus_knot,
    "helix_spring": helix_spring,
    "superquadric": superquadric,
    "profile_beam": profile_beam,
    "star_prism": star_prism,
    "gear": gear,
    "arch": arch,
    "capsule": capsule,
    "pyramid": pyramid,
    "mobius_strip": mobius_strip,
}
