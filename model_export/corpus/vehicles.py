"""Shape families of vehicles and machines: planes, cars, boats, rockets, bicycles, windmills."""

from __future__ import annotations

import numpy as np

from model_export.corpus.meshes import (
    Mesh,
    box,
    cylinder,
    extrude,
    grid_surface,
    lathe,
    merge,
    rod,
    rotation,
    transformed,
    tube,
)

_Y = rotation("x", np.pi / 2)  # maps the z axis of a lathe onto -y; vehicles point along y
_X = rotation("y", np.pi / 2)  # maps z onto x: wheels and axles
_PROFILE_YZ = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])  # extrusion (u, v, w) -> (w, u, v)


def _wing(span: float, root: float, tip: float, sweep: float, t: float) -> Mesh:
    """Flat tapered wing in the xy-plane, root chord at x=0, extending to +x."""
    outline = [(0, root / 2), (span, sweep + tip / 2), (span, sweep - tip / 2), (0, -root / 2)]
    return extrude(outline, t, z0=-t / 2)


def _mirror_x(mesh: Mesh) -> Mesh:
    return merge([mesh, transformed(mesh, scale=(-1, 1, 1))])


def airplane(rng: np.random.Generator) -> Mesh:
    """Fuselage, swept wings, tailplane and fin, 0-4 engines, optional T-tail."""
    length, radius = rng.uniform(2.0, 4.0), rng.uniform(0.12, 0.3)
    s = np.linspace(0, 1, 16)
    body_r = (
        radius * np.minimum(1.0, np.sqrt(s / 0.15 + 1e-6)) * np.minimum(1, (1 - s) / 0.35 + 0.2)
    )
    parts = [transformed(lathe(body_r, s * length), rotation_matrix=_Y, translation=(0, length, 0))]
    span, chord = rng.uniform(0.8, 2.0) * length / 2, rng.uniform(0.2, 0.45) * length / 2
    sweep = -rng.uniform(0.0, 0.8) * span
    wing_y = length * rng.uniform(0.45, 0.6)
    wing = _wing(span, chord, chord * rng.uniform(0.2, 0.6), sweep, 0.04)
    parts.append(_mirror_x(transformed(wing, translation=(0, wing_y, 0))))
    tail = _wing(span * 0.3, chord * 0.5, chord * 0.25, sweep * 0.3, 0.03)
    fin_h = rng.uniform(0.15, 0.4) * length / 2
    fin = transformed(
        _wing(fin_h, chord * 0.6, chord * 0.3, sweep * 0.3, 0.03),
        rotation_matrix=rotation("y", -np.pi / 2),
        translation=(0, 0.1 * length, 0),
    )
    t_tail = rng.random() < 0.3
    parts += [
        fin,
        _mirror_x(transformed(tail, translation=(0, 0.08 * length, fin_h if t_tail else 0))),
    ]
    for k in range(int(rng.choice([0, 1, 2]))):
        x = span * (0.3 + 0.3 * k)
        engine = lathe([0.08, 0.1, 0.08], [0, 0.2, 0.4])
        for sx in (1, -1):
            parts.append(
                transformed(
                    engine,
                    rotation_matrix=_Y,
                    translation=(sx * x, wing_y + sweep * x / span, -0.1),
                )
            )
    return merge(parts)


def car(rng: np.random.Generator) -> Mesh:
    """Lower body, a cabin (or none, for a pick-up bed) and four wheels."""
    length, w, h = rng.uniform(3.0, 5.0), rng.uniform(1.4, 2.0), rng.uniform(0.4, 0.8)
    wheel_r = rng.uniform(0.25, 0.45)
    parts = [box((w, length, h), (0, 0, wheel_r + h / 2 - 0.1))]
    cab_l, cab_h = rng.uniform(0.3, 0.6) * length, rng.uniform(0.3, 0.8)
    cab_y = rng.uniform(-0.2, 0.2) * length
    z0 = wheel_r + h - 0.1
    slant = rng.uniform(0.05, 0.4) * cab_l
    cab = extrude(
        [
            (cab_y - cab_l / 2, z0),
            (cab_y + cab_l / 2, z0),
            (cab_y + cab_l / 2 - slant, z0 + cab_h),
            (cab_y - cab_l / 2 + slant * 0.5, z0 + cab_h),
        ],
        w * 0.9,
        z0=-w * 0.45,
    )
    parts.append(transformed(cab, rotation_matrix=_PROFILE_YZ))
    for sx in (-1, 1):
        for sy in (-0.35, 0.35):
            wheel = cylinder(wheel_r, 0.25, segments=16)
            parts.append(
                transformed(
                    wheel, rotation_matrix=_X, translation=(sx * w / 2, sy * length, wheel_r)
                )
            )
    return merge(parts)


def boat(rng: np.random.Generator) -> Mesh:
    """Open or decked hull with a pointed bow, optional cabin and mast."""
    length, beam, depth = rng.uniform(2.0, 6.0), rng.uniform(0.6, 2.0), rng.uniform(0.3, 1.0)
    u = np.linspace(0, 1, 16)  # along the hull, stern to bow
    v = np.linspace(-1, 1, 13)  # across, gunwale to gunwale through the keel
    half = beam / 2 * np.sqrt(np.clip(1 - u ** rng.uniform(2, 5), 0, 1))[:, None]
    x = half * np.sin(v * np.pi / 2)[None, :]
    z = depth * (1 - np.cos(v * np.pi / 2)[None, :] ** rng.uniform(0.5, 2))
    z = z + 0 * u[:, None]
    y = np.repeat((u * length)[:, None], len(v), 1)
    parts = [grid_surface(np.stack([x, y, z], -1))]
    if rng.random() < 0.5:
        parts.append(box((beam * 0.98, length * 0.9, 0.02), (0, length * 0.45, depth)))
    if rng.random() < 0.5:
        cl = rng.uniform(0.2, 0.4) * length
        parts.append(box((beam * 0.6, cl, rng.uniform(0.3, 0.8)), (0, length * 0.4, depth + 0.25)))
    if rng.random() < 0.4:
        mast = rng.uniform(1.0, 2.5) * depth + length * 0.3
        parts.append(rod((0, length * 0.55, depth), (0, length * 0.55, depth + mast), 0.03))
    return merge(parts)


def rocket(rng: np.random.Generator) -> Mesh:
    """Body with a nose cone, 3-6 fins and 0-4 strap-on boosters."""
    h, r = rng.uniform(2.0, 5.0), rng.uniform(0.15, 0.4)
    nose = rng.uniform(0.1, 0.3) * h
    s = np.linspace(0, 1, 8)
    parts = [
        lathe(
            np.concatenate([[r * 0.8, r], r * np.sqrt(1 - s[1:] ** 2)]),
            np.concatenate([[0, 0.05 * h], h - nose + nose * s[1:]]),
        )
    ]
    n_fins, fin = int(rng.integers(3, 7)), rng.uniform(0.5, 2.0) * r
    fin_mesh = extrude(
        [(r * 0.9, 0), (r + fin, -0.05 * h), (r + fin * 0.5, 0.25 * h), (r * 0.9, 0.3 * h)],
        0.03,
        z0=-0.015,
    )
    fin_mesh = transformed(fin_mesh, rotation_matrix=rotation("x", np.pi / 2))
    parts += [
        transformed(fin_mesh, rotation_matrix=rotation("z", 2 * np.pi * k / n_fins))
        for k in range(n_fins)
    ]
    n_boost = int(rng.choice([0, 0, 2, 3, 4]))
    br, bh = r * rng.uniform(0.3, 0.6), h * rng.uniform(0.3, 0.6)
    for k in range(n_boost):
        a = 2 * np.pi * (k + 0.5) / max(n_boost, 1)
        booster = lathe([br, br, 0.01], [0, bh, bh * 1.2])
        parts.append(
            transformed(booster, translation=((r + br) * np.cos(a), (r + br) * np.sin(a), 0))
        )
    return merge(parts)


def bicycle(rng: np.random.Generator) -> Mesh:
    """Two wheels (tyre rings with spokes), a diamond or step-through frame, saddle, handlebar."""
    wheel_r, base = rng.uniform(0.25, 0.4), rng.uniform(0.9, 1.2)
    s = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    ring = np.stack([0 * s, wheel_r * np.cos(s), wheel_r * (1 + np.sin(s))], 1)
    rear, front = np.array([0, 0.0, wheel_r]), np.array([0, base, wheel_r])
    parts = []
    for hub in (rear, front):
        parts.append(tube(ring + hub - (0, 0, wheel_r), 0.025, closed=True, segments=8))
        n_spokes = int(rng.integers(0, 9))
        parts += [
            rod(hub, hub + wheel_r * np.array([0, np.cos(a), np.sin(a)]), 0.006, segments=4)
            for a in np.linspace(0, np.pi, n_spokes, endpoint=False)
        ]
    seat = rear + (0, base * rng.uniform(0.3, 0.4), rng.uniform(0.5, 0.8))
    bottom = rear + (0, base * 0.45, -0.05)
    head = front + (0, -base * 0.15, rng.uniform(0.45, 0.7))
    top = seat + (0, 0.05, -0.05) if rng.random() < 0.6 else bottom + (0, 0.1, 0.1)
    for a, b in [
        (rear, seat),
        (rear, bottom),
        (bottom, seat),
        (bottom, head),
        (top, head),
        (head, front),
    ]:
        parts.append(rod(a, b, 0.02, segments=6))
    parts.append(box((0.12, 0.25, 0.05), seat + (0, 0, 0.08)))
    bar = rng.uniform(0.4, 0.7)
    parts += [
        rod(head, head + (0, 0, 0.12), 0.02),
        rod(head + (-bar / 2, 0, 0.12), head + (bar / 2, 0, 0.12), 0.015),
    ]
    return merge(parts)


def helicopter(rng: np.random.Generator) -> Mesh:
    """Ellipsoidal cabin, tail boom with a rotor, 2-5 main blades, skids or none."""
    body_l, body_r = rng.uniform(1.0, 2.0), rng.uniform(0.3, 0.6)
    phi = np.linspace(-np.pi / 2, np.pi / 2, 10)
    cabin = transformed(
        lathe(body_r * np.cos(phi), body_l / 2 * np.sin(phi), caps=False),
        rotation_matrix=_Y,
        scale=(1, 1, rng.uniform(0.8, 1.3)),
    )
    boom = rng.uniform(1.0, 2.0) * body_l
    parts = [cabin, rod((0, 0, 0.1), (0, -body_l / 2 - boom, 0.3), 0.06 + 0.1 * body_r)]
    parts.append(box((0.04, 0.3, 0.4), (0, -body_l / 2 - boom, 0.4)))
    n, blade = int(rng.integers(2, 6)), rng.uniform(0.8, 1.6) * body_l
    mast_top = body_r * 1.2 + 0.1
    parts.append(rod((0, 0, body_r * 0.8), (0, 0, mast_top), 0.05))
    parts += [
        transformed(
            box((blade, 0.12, 0.02), (blade / 2, 0, mast_top)),
            rotation_matrix=rotation("z", 2 * np.pi * k / n),
        )
        for k in range(n)
    ]
    if rng.random() < 0.6:
        for x in (-body_r, body_r):
            parts.append(rod((x, -body_l / 2, -body_r - 0.2), (x, body_l / 2, -body_r - 0.2), 0.03))
            parts += [
                rod((x * 0.7, y, -body_r * 0.6), (x, y, -body_r - 0.2), 0.02)
                for y in (-body_l / 4, body_l / 4)
            ]
    return merge(parts)


def windmill(rng: np.random.Generator) -> Mesh:
    """Tapered tower (round or lattice-free square), a nacelle and 2-6 blades."""
    h = rng.uniform(2.0, 5.0)
    base_r = rng.uniform(0.1, 0.5)
    tower = lathe(
        [base_r, base_r * rng.uniform(0.2, 0.8)], [0, h], segments=int(rng.choice([4, 8, 24]))
    )
    n, blade = int(rng.integers(2, 7)), rng.uniform(0.4, 0.9) * h
    width = rng.uniform(0.03, 0.12) * blade
    hub = np.array([0, -0.3, h])
    parts = [tower, box((0.3, 0.7, 0.3), (0, 0, h)), rod(hub, hub + (0, -0.1, 0), 0.12)]
    for k in range(n):
        b = box((width, 0.03, blade), (0, 0, blade / 2))
        parts.append(
            transformed(
                b, rotation_matrix=rotation("y", 2 * np.pi * k / n), translation=hub + (0, -0.05, 0)
            )
        )
    return merge(parts)


FAMILIES = {
    "airplane": airplane,
    "car": car,
    "boat": boat,
    "rocket": rocket,
    "bicycle": bicycle,
    "helicopter": helicopter,
    "windmill": windmill,
}
