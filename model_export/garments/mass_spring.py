"""A second cloth model: a damped mass-spring network, integrated explicitly (numba).

Different physics and numerics from the product's XPBD solver (`model_export.garments.xpbd`),
so that what a classifier learns cannot be one solver's way of draping:

- forces, not constraints: linear springs on the mesh edges (stretch) and across the edges'
  two triangles (bending, Provot's "flexion" springs), gravity and viscous damping, stepped
  with symplectic Euler at a small fixed time step;
- stretch held by Provot's (1995) strain limit, a few passes that shorten only the springs
  stretched past `max_strain`, instead of hard constraints and a geodesic tether;
- no self-collision and no torsional friction at the gripper: layers may pass through each
  other and the garment may keep a slow spin, as in simple game-engine cloth.

Stiffness (ranges stated here): stretch `stretch_k_n_per_m` per unit rest length, bending
`bend_k_scale` / XPBD compliance of the fabric.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from model_export.garments.cloth import ClothModel, edge_strain
from model_export.garments.hanging import (
    GARMENT_CLASSES,
    GarmentItem,
    HungGarment,
    area_weighted_vertex,
    start_pose,
)

SPRING_GRASPS = ("random", "lowest")


@dataclass(frozen=True)
class SpringConfig:
    """Time stepping and stiffness of the mass-spring model; SI units."""

    dt_s: float = 1.0 / 1200.0
    steps_per_frame: int = 20
    max_frames: int = 300
    min_frames: int = 30
    settle_speed_m_per_s: float = 0.05
    settle_frames: int = 8
    stretch_k_n_per_m: float = 0.5
    bend_k_scale: float = 0.5
    damping_per_s: float = 3.0
    max_strain: float = 0.04
    strain_passes: int = 4
    gravity_m_per_s2: float = 9.81


@njit(cache=True)
def _spring_forces(x, v, f, springs, rest, k, mass, damping, gravity):
    n = x.shape[0]
    for i in range(n):
        f[i, 0] = -damping * mass[i] * v[i, 0]
        f[i, 1] = -damping * mass[i] * v[i, 1]
        f[i, 2] = -damping * mass[i] * v[i, 2] - gravity * mass[i]
    for s in range(springs.shape[0]):
        a, b = springs[s, 0], springs[s, 1]
        d0 = x[b, 0] - x[a, 0]
        d1 = x[b, 1] - x[a, 1]
        d2 = x[b, 2] - x[a, 2]
        length = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if length < 1e-9:
            continue
        mag = k[s] * (length - rest[s]) / length
        f[a, 0] += mag * d0
        f[a, 1] += mag * d1
        f[a, 2] += mag * d2
        f[b, 0] -= mag * d0
        f[b, 1] -= mag * d1
        f[b, 2] -= mag * d2


@njit(cache=True)
def _limit_strain(x, pin, edges, rest, max_strain):
    for e in range(edges.shape[0]):
        a, b = edges[e, 0], edges[e, 1]
        d0 = x[b, 0] - x[a, 0]
        d1 = x[b, 1] - x[a, 1]
        d2 = x[b, 2] - x[a, 2]
        length = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        limit = rest[e] * (1.0 + max_strain)
        if length <= limit:
            continue
        excess = (length - limit) / length
        wa = 0.0 if a == pin else 1.0
        wb = 0.0 if b == pin else 1.0
        if wa + wb == 0.0:
            continue
        sa, sb = excess * wa / (wa + wb), excess * wb / (wa + wb)
        x[a, 0] += sa * d0
        x[a, 1] += sa * d1
        x[a, 2] += sa * d2
        x[b, 0] -= sb * d0
        x[b, 1] -= sb * d1
        x[b, 2] -= sb * d2


@njit(cache=True)
def _run(x, mass, pin, springs, rest, k, edges, edge_rest, dt, steps, max_frames, min_frames,
         settle_speed, settle_frames, damping, max_strain, passes, gravity):  # fmt: skip
    n = x.shape[0]
    v = np.zeros_like(x)
    f = np.zeros_like(x)
    prev = np.empty_like(x)
    pin_pos = x[pin].copy()
    calm = 0
    for frame in range(max_frames):
        for _ in range(steps):
            _spring_forces(x, v, f, springs, rest, k, mass, damping, gravity)
            prev[:] = x
            for i in range(n):
                for c in range(3):
                    v[i, c] += dt * f[i, c] / mass[i]
                    x[i, c] += dt * v[i, c]
            x[pin] = pin_pos
            for _ in range(passes):
                _limit_strain(x, pin, edges, edge_rest, max_strain)
            for i in range(n):
                for c in range(3):
                    v[i, c] = (x[i, c] - prev[i, c]) / dt
            v[pin, :] = 0.0
        max_v2 = 0.0
        for i in range(n):
            s = v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2
            if s > max_v2:
                max_v2 = s
        calm = calm + 1 if max_v2 < settle_speed * settle_speed else 0
        if frame + 1 >= min_frames and calm >= settle_frames:
            return frame + 1, True
    return max_frames, False


def settle_with_springs(
    model: ClothModel, positions_m: np.ndarray, pin: int, cfg: SpringConfig = SpringConfig()
) -> tuple[np.ndarray, int, bool]:
    """Hold `pin` and integrate the mass-spring network until still or `cfg.max_frames`.

    Parameters
    ----------
    model : the garment's masses, edges and bending pairs (the same topology XPBD uses).
    positions_m : (V, 3) float64, metres, world frame (z up); not modified.

    Returns
    -------
    (V, 3) float64 settled positions, frames simulated, whether it settled.
    """
    x = np.array(positions_m, dtype=np.float64)
    springs = np.concatenate([model.edges, model.bend_pairs]).astype(np.int64)
    rest = np.concatenate([model.edge_rest_m, model.bend_rest_m])
    k_stretch = cfg.stretch_k_n_per_m / np.maximum(model.edge_rest_m, 1e-4)
    k_bend = cfg.bend_k_scale / np.maximum(model.bend_compliance_m_per_n, 1e-9)
    k = np.concatenate([k_stretch, k_bend])
    frames, settled = _run(
        x, np.maximum(model.mass_kg, 1e-7), pin, springs, rest, k,
        model.edges.astype(np.int64), model.edge_rest_m, cfg.dt_s, cfg.steps_per_frame,
        cfg.max_frames, cfg.min_frames, cfg.settle_speed_m_per_s, cfg.settle_frames,
        cfg.damping_per_s, cfg.max_strain, cfg.strain_passes, cfg.gravity_m_per_s2,
    )  # fmt: skip
    return x, int(frames), bool(settled)


def hang_with_springs(
    item: GarmentItem, grasp_mode: str, config_seed: int, cfg: SpringConfig = SpringConfig()
) -> HungGarment:
    """Grasp `item` at a random point (or regrasp it at its lowest) and hang it with this model.

    The grasp and start pose are drawn as `model_export.garments.hanging.hang_garment` draws
    them, from a seed stream of their own."""
    if grasp_mode not in SPRING_GRASPS:
        raise ValueError(f"grasp mode {grasp_mode!r} is not one of {SPRING_GRASPS}")
    rng = np.random.default_rng(
        [config_seed, item.item_seed, GARMENT_CLASSES.index(item.class_name), 0x5B]
    )
    pin = area_weighted_vertex(item, rng)
    x = start_pose(item, pin, rng, crumple=rng.random() < 0.5)
    x, n_frames, settled = settle_with_springs(item.cloth, x, pin, cfg)
    if grasp_mode == "lowest":
        pin = int(np.argmin(x[:, 2]))
        x, more, settled = settle_with_springs(item.cloth, x, pin, cfg)
        n_frames += more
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
        mean_stretch=float(np.abs(edge_strain(item.cloth, x)).mean()),
    )
