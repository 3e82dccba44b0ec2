"""Shape families assembled from boxes and rods: furniture, stairs and ladders."""

from __future__ import annotations

import numpy as np

from model_export.corpus.meshes import Mesh, box, cylinder, merge, rod


def _legs(rng: np.random.Generator, w: float, d: float, h: float, t: float) -> list[Mesh]:
    """Four (sometimes splayed) legs under a w x d footprint, from z=0 up to z=h."""
    inset = rng.uniform(0.0, 0.15)
    splay = rng.uniform(0.0, 0.1) if rng.random() < 0.3 else 0.0
    legs = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = sx * (w / 2 - t - inset * w / 2), sy * (d / 2 - t - inset * d / 2)
            legs.append(rod((x * (1 + splay), y * (1 + splay), 0), (x, y, h), t, segments=6))
    return legs


def table(rng: np.random.Generator) -> Mesh:
    """Dining or coffee table: rectangular or round top on four legs or a pedestal."""
    w, d, h = rng.uniform(0.8, 2.5), rng.uniform(0.6, 1.4), rng.uniform(0.35, 1.1)
    top_t = rng.uniform(0.03, 0.1)
    round_top = rng.random() < 0.35
    parts = [
        cylinder(w / 2, top_t, center=(0, 0, h), segments=32)
        if round_top
        else box((w, d, top_t), (0, 0, h))
    ]
    if rng.random() < 0.3:
        parts += [
            cylinder(0.06, h, center=(0, 0, h / 2)),
            cylinder(rng.uniform(0.2, 0.4) * w, 0.05, center=(0, 0, 0.025)),
        ]
    else:
        dd = w * 0.7 if round_top else d
        parts += _legs(rng, w * (0.7 if round_top else 1), dd, h, rng.uniform(0.02, 0.06))
        if rng.random() < 0.4:
            parts.append(box((w * 0.8, dd * 0.8, 0.02), (0, 0, h * rng.uniform(0.15, 0.4))))
    return merge(parts)


def chair(rng: np.random.Generator) -> Mesh:
    """Seat on legs with a backrest of panel or slats, optional armrests."""
    w, d = rng.uniform(0.4, 0.7), rng.uniform(0.4, 0.7)
    seat_h, back_h = rng.uniform(0.35, 0.55), rng.uniform(0.3, 0.8)
    t = rng.uniform(0.02, 0.04)
    parts = [box((w, d, 0.05), (0, 0, seat_h))] + _legs(rng, w, d, seat_h, t)
    top = seat_h + back_h
    if rng.random() < 0.5:
        parts.append(box((w, 0.04, back_h), (0, d / 2 - 0.02, seat_h + back_h / 2)))
    else:
        for x in (-w / 2 + t, w / 2 - t):
            parts.append(box((t * 2, t * 2, back_h), (x, d / 2 - t, seat_h + back_h / 2)))
        n = int(rng.integers(1, 6))
        for k in range(n):
            z = seat_h + back_h * (0.3 + 0.7 * (k + 1) / (n + 1)) if n > 1 else top - 0.05
            parts.append(box((w, 0.03, rng.uniform(0.03, 0.1)), (0, d / 2 - t, z)))
    if rng.random() < 0.35:
        arm_h = seat_h + rng.uniform(0.15, 0.3)
        for x in (-w / 2, w / 2):
            parts += [
                box((0.05, d, 0.04), (x, 0, arm_h)),
                rod((x, -d / 2 + 0.03, seat_h), (x, -d / 2 + 0.03, arm_h), 0.02),
            ]
    return merge(parts)


def shelf(rng: np.random.Generator) -> Mesh:
    """Bookcase: two sides, 2-7 boards, an optional back panel and plinth."""
    w, d, h = rng.uniform(0.5, 2.0), rng.uniform(0.2, 0.5), rng.uniform(0.5, 2.2)
    t = rng.uniform(0.015, 0.04)
    parts = [box((t, d, h), (x, 0, h / 2)) for x in (-w / 2, w / 2)]
    n = int(rng.integers(2, 8))
    parts += [box((w, d, t), (0, 0, h * k / (n - 1) * 0.98 + t)) for k in range(n)]
    if rng.random() < 0.6:
        parts.append(box((w, 0.01, h), (0, d / 2, h / 2)))
    if rng.random() < 0.3:
        parts.append(box((t, d, h), (w * rng.uniform(-0.3, 0.3), 0, h / 2)))
    return merge(parts)


def bed(rng: np.random.Generator) -> Mesh:
    """Frame with a mattress, a headboard, an optional footboard and 0-2 pillows."""
    w, length = rng.uniform(0.9, 2.0), rng.uniform(1.9, 2.2)
    frame_h, mattress = rng.uniform(0.2, 0.45), rng.uniform(0.12, 0.3)
    parts = [
        box((w, length, 0.1), (0, 0, frame_h)),
        box((w * 0.97, length * 0.97, mattress), (0, 0, frame_h + 0.05 + mattress / 2)),
    ]
    parts += _legs(rng, w, length, frame_h, 0.04)
    head = rng.uniform(0.4, 1.2)
    parts.append(box((w, 0.06, frame_h + head), (0, length / 2, (frame_h + head) / 2)))
    if rng.random() < 0.5:
        foot = rng.uniform(0.1, 0.5)
        parts.append(box((w, 0.05, frame_h + foot), (0, -length / 2, (frame_h + foot) / 2)))
    n_pillows = int(rng.integers(0, 3))
    for k in range(n_pillows):
        x = 0.0 if n_pillows == 1 else (k - 0.5) * w / 2
        parts.append(
            box(
                (w / max(n_pillows, 1) * 0.8, 0.35, 0.12),
                (x, length / 2 - 0.3, frame_h + mattress + 0.1),
            )
        )
    return merge(parts)


def sofa(rng: np.random.Generator) -> Mesh:
    """Base, back, two (or no) arms and 1-4 seat cushions."""
    w, d = rng.uniform(0.8, 2.8), rng.uniform(0.7, 1.0)
    base_h, back_h = rng.uniform(0.2, 0.4), rng.uniform(0.3, 0.6)
    back_t = rng.uniform(0.12, 0.25)
    parts = [
        box((w, d, base_h), (0, 0, base_h / 2 + 0.08)),
        box((w, back_t, back_h), (0, d / 2 - back_t / 2, base_h + 0.08 + back_h / 2)),
    ]
    arm_w = rng.uniform(0.08, 0.25)
    if rng.random() < 0.8:
        arm_h = base_h + rng.uniform(0.1, 0.3)
        parts += [box((arm_w, d, arm_h), (x, 0, arm_h / 2 + 0.08)) for x in (-w / 2, w / 2)]
    n = int(rng.integers(1, 5))
    cw = w / n
    parts += [
        box((cw * 0.95, d - back_t, 0.12), (-w / 2 + cw * (k + 0.5), -back_t / 2, base_h + 0.14))
        for k in range(n)
    ]
    parts += _legs(rng, w, d, 0.1, 0.03)
    return merge(parts)


def cabinet(rng: np.random.Generator) -> Mesh:
    """Box body with a grid of drawer or door fronts, knobs, optional legs."""
    w, d, h = rng.uniform(0.4, 1.6), rng.uniform(0.3, 0.7), rng.uniform(0.4, 2.0)
    lift = rng.uniform(0.05, 0.3) if rng.random() < 0.4 else 0.0
    parts = [box((w, d, h), (0, 0, lift + h / 2))]
    if lift:
        parts += _legs(rng, w, d, lift, 0.03)
    rows, cols = int(rng.integers(1, 6)), int(rng.integers(1, 4))
    for i in range(rows):
        for j in range(cols):
            x, z = -w / 2 + w * (j + 0.5) / cols, lift + h * (i + 0.5) / rows
            parts.append(box((w / cols * 0.9, 0.02, h / rows * 0.9), (x, -d / 2 - 0.01, z)))
            parts.append(box((0.05, 0.04, 0.03), (x, -d / 2 - 0.04, z)))
    return merge(parts)


def desk(rng: np.random.Generator) -> Mesh:
    """Writing desk: a top on legs, on one or two drawer pedestals, or on slab ends."""
    w, d, h = rng.uniform(1.0, 2.0), rng.uniform(0.5, 0.9), rng.uniform(0.7, 0.8)
    parts = [box((w, d, 0.04), (0, 0, h))]
    kind = rng.integers(3)
    if kind == 0:
        parts += _legs(rng, w, d, h, 0.03)
    else:
        ped_w = rng.uniform(0.3, 0.5)
        sides = [-1] if kind == 1 and rng.random() < 0.5 else [-1, 1]
        for s in sides:
            x = s * (w / 2 - ped_w / 2)
            parts.append(box((ped_w, d * 0.95, h), (x, 0, h / 2)))
            n = int(rng.integers(2, 5))
            parts += [
                box((ped_w * 0.9, 0.02, h / n * 0.85), (x, -d / 2, h * (k + 0.5) / n))
                for k in range(n)
            ]
        if len(sides) == 1:
            parts.append(box((0.04, d * 0.95, h), (w / 2 - 0.02, 0, h / 2)))
    if rng.random() < 0.3:
        parts.append(box((w, 0.03, rng.uniform(0.2, 0.5)), (0, d / 2, h + 0.2)))
    return merge(parts)


def bench(rng: np.random.Generator) -> Mesh:
    """Long seat of planks on legs or slab ends, sometimes with a backrest."""
    w, d, h = rng.uniform(1.0, 3.0), rng.uniform(0.3, 0.6), rng.uniform(0.35, 0.5)
    n = int(rng.integers(1, 5))
    parts = [box((w, d / n * 0.9, 0.04), (0, -d / 2 + d * (k + 0.5) / n, h)) for k in range(n)]
    if rng.random() < 0.5:
        parts += [box((0.06, d, h), (x, 0, h / 2)) for x in (-w / 2.4, w / 2.4)]
    else:
        parts += _legs(rng, w * 0.9, d, h, 0.035)
    if rng.random() < 0.45:
        back = rng.uniform(0.3, 0.5)
        parts += [box((w, 0.03, 0.1), (0, d / 2, h + back * f)) for f in (0.5, 1.0)]
        parts += [box((0.05, 0.04, back), (x, d / 2, h + back / 2)) for x in (-w / 2.4, w / 2.4)]
    return merge(parts)


def stool(rng: np.random.Generator) -> Mesh:
    """Round or square seat on 3-4 legs with rings, or a bar stool on a central post."""
    r, h = rng.uniform(0.15, 0.25), rng.uniform(0.4, 0.85)
    parts = [
        cylinder(r, 0.05, center=(0, 0, h))
        if rng.random() < 0.7
        else box((2 * r, 2 * r, 0.05), (0, 0, h))
    ]
    if rng.random() < 0.3:
        parts += [cylinder(0.03, h, center=(0, 0, h / 2)), cylinder(r * 1.2, 0.03)]
    else:
        n, splay = int(rng.integers(3, 5)), rng.uniform(1.0, 1.5)
        for k in range(n):
            a = 2 * np.pi * (k + 0.5) / n
            c, s = np.cos(a), np.sin(a)
            parts.append(
                rod(
                    (r * splay * c, r * splay * s, 0),
                    (0.8 * r * c, 0.8 * r * s, h),
                    0.02,
                    segments=6,
                )
            )
        if rng.random() < 0.6:
            z = h * rng.uniform(0.25, 0.45)
            rr = r * (splay - (splay - 0.8) * z / h)
            ring = [
                (rr * np.cos(t), rr * np.sin(t), z) for t in 2 * np.pi * (np.arange(n) + 0.5) / n
            ]
            parts += [rod(ring[k - 1], ring[k], 0.012, segments=6) for k in range(n)]
    return merge(parts)


def stairs(rng: np.random.Generator) -> Mesh:
    """Straight flight of 3-14 steps, solid or open-riser, with 0-2 railings."""
    n, w = int(rng.integers(3, 15)), rng.uniform(0.6, 2.0)
    rise, run = rng.uniform(0.12, 0.22), rng.uniform(0.2, 0.35)
    solid = rng.random() < 0.5
    parts = []
    for k in range(n):
        z = rise * (k + 1)
        if solid:
            parts.append(box((w, run, z), (0, run * (k + 0.5), z / 2)))
        else:
            parts.append(box((w, run, 0.04), (0, run * (k + 0.5), z)))
    if not solid:
        parts += [rod((x, 0, 0), (x, run * n, rise * n), 0.04) for x in (-w / 2, w / 2)]
    for x in [(-w / 2), (w / 2)][: int(rng.integers(0, 3))]:
        parts.append(rod((x, 0, 0.9), (x, run * n, rise * n + 0.9), 0.025))
        parts += [
            rod((x, run * k, rise * k), (x, run * k, rise * k + 0.9), 0.015)
            for k in range(0, n + 1, 3)
        ]
    return merge(parts)


def ladder(rng: np.random.Generator) -> Mesh:
    """Two rails with 4-12 rungs, a single leaning ladder or an A-frame step ladder."""
    h, w, n = rng.uniform(1.0, 3.0), rng.uniform(0.3, 0.6), int(rng.integers(4, 13))
    tilt = rng.uniform(0.15, 0.35) * h
    sides = [1, -1] if rng.random() < 0.5 else [1]
    parts = []
    for s in sides:
        foot = s * tilt
        for x in (-w / 2, w / 2):
            parts.append(rod((x, foot, 0), (x, 0, h), 0.025, segments=6))
        if s == 1:
            parts += [
                rod(
                    (-w / 2, foot * (1 - f), h * f),
                    (w / 2, foot * (1 - f), h * f),
                    0.015,
                    segments=6,
                )
                for f in (np.arange(n) + 0.5) / n
            ]
    return merge(parts)


FAMILIES = {
    "table": table,
    "chair": chair,
    "shelf": shelf,
    "bed": bed,
    "sofa": sofa,
    "cabinet": cabinet,
    "desk": desk,
    "bench": bench,
    "stool": stool,
    "stairs": stairs,
    "ladder": ladder,
}
