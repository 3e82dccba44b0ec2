"""Cloth-like shape families: thin sheets and shells as fabric falls, with no garment's shape.

The procedural corpus is otherwise of solid objects (furniture, vehicles, primitives); a hanging
garment is a thin, folded, open surface. These families give the pretraining network such
surfaces to tell apart, without drawing any garment class: a sheet hung from one point, a sheet
hung from its top edge, an open tube with folds, a crumpled shell. Each is a parametric grid
(`meshes.grid_surface`) with random folds; the corpus normalises scale afterwards.

They join the corpus only when it is built with ``--cloth-like``
(`model_export.corpus.build`), as classes after the others, so that the classes and shapes of
the corpus the paper bundle was pretrained on keep their indices and bits.
"""

from __future__ import annotations

import numpy as np

from model_export.corpus.meshes import Mesh, grid_surface, rotation, transformed


def _folds(rng: np.random.Generator, angle: np.ndarray, n_max: int = 9) -> np.ndarray:
    """A random sum of three fold waves around `angle` (radians), roughly in [-1, 1]."""
    out = np.zeros_like(angle)
    for _ in range(3):
        n = rng.integers(2, n_max + 1)
        out += rng.uniform(0.2, 1.0) * np.cos(n * angle + rng.uniform(0, 2 * np.pi))
    return out / 2.0


def draped_sheet(rng: np.random.Generator) -> Mesh:
    """A sheet held at one point (a corner, or a point of an edge) and hanging: a pleated cone.

    Each material point falls straight down by its distance from the grasp; its angle about the
    vertical is the material angle spread around the cone, its radius grows with the drop,
    modulated by folds.
    """
    spread = rng.uniform(0.5, 1.0) * 2 * np.pi  # how far round the hanging sheet wraps
    length = rng.uniform(0.6, 1.0)
    drop = np.linspace(0.02, length, 24)[:, None]
    angle = np.linspace(-spread / 2, spread / 2, 48)[None, :]
    opening = rng.uniform(0.15, 0.45)
    radius = drop * opening * (1 + rng.uniform(0.2, 0.6) * _folds(rng, angle + 0 * drop))
    hem = 1 + rng.uniform(0.0, 0.25) * _folds(rng, angle, 4)  # an uneven lower edge
    z = -drop * hem
    grid = np.stack([radius * np.cos(angle), radius * np.sin(angle), z], -1)
    return transformed(grid_surface(grid), scale=(1.0, rng.uniform(0.5, 1.0), 1.0))


def curtain(rng: np.random.Generator) -> Mesh:
    """A sheet hung from its top edge (or two corners, sagging between them), folds below."""
    width, height = rng.uniform(0.4, 1.0), rng.uniform(0.5, 1.0)
    u = np.linspace(0, 1, 40)[None, :]
    v = np.linspace(0, 1, 24)[:, None]
    sag = rng.uniform(0.0, 0.35) if rng.random() < 0.5 else 0.0
    x = width * (u - 0.5) * (1 - rng.uniform(0.0, 0.5) * v)  # gathered towards the hem
    k = rng.uniform(1.5, 5.0)
    depth = rng.uniform(0.03, 0.12) * (0.3 + v) * np.sin(2 * np.pi * k * u + rng.uniform(0, 6.3))
    depth = depth + 0.04 * _folds(rng, 2 * np.pi * u + 0 * v, 6) * v
    z = -height * v - sag * (1 - (2 * u - 1) ** 2) * (1 - v)
    grid = np.stack([x + 0 * v, depth, z], -1)
    return grid_surface(grid)


def open_sleeve(rng: np.random.Generator) -> Mesh:
    """A thin open tube with lengthwise folds, tapered and bent: no caps, both ends open."""
    length = rng.uniform(0.5, 1.0)
    s = np.linspace(0, 1, 28)[:, None]
    theta = np.linspace(0, 2 * np.pi, 32, endpoint=False)[None, :]
    r0 = rng.uniform(0.08, 0.25) * (1 + rng.uniform(-0.5, 0.5) * s)
    flat = rng.uniform(0.3, 1.0)  # a flattened tube, like a sleeve that hangs empty
    radius = r0 * (1 + rng.uniform(0.1, 0.35) * _folds(rng, theta + 0 * s))
    bend = rng.uniform(-0.4, 0.4) * length
    x = radius * np.cos(theta) + bend * s**2
    y = flat * radius * np.sin(theta)
    grid = np.stack([x, y, -length * s + 0 * theta], -1)
    return grid_surface(grid, wrap_cols=True)


def crumpled_shell(rng: np.random.Generator) -> Mesh:
    """A part of an ellipsoid's surface with a crumpled, random low-frequency relief."""
    lat = np.linspace(-rng.uniform(0.3, 1.4), rng.uniform(0.3, 1.4), 20)[:, None]
    lon = np.linspace(0, rng.uniform(0.6, 1.0) * 2 * np.pi, 40)[None, :]
    relief = np.ones_like(lat * lon)
    for _ in range(4):
        a, b = rng.integers(1, 6, 2)
        relief += (
            rng.uniform(0.03, 0.12)
            * np.sin(a * lat + rng.uniform(0, 6.3))
            * np.cos(b * lon + rng.uniform(0, 6.3))
        )
    axes = rng.uniform(0.4, 1.0, 3)
    grid = np.stack(
        [
            axes[0] * relief * np.cos(lat) * np.cos(lon),
            axes[1] * relief * np.cos(lat) * np.sin(lon),
            axes[2] * relief * np.sin(lat),
        ],
        -1,
    )
    tilt = rotation("x", rng.uniform(0, np.pi))
    return transformed(grid_surface(grid), rotation_matrix=tilt)


FAMILIES = {
    "draped_sheet": draped_sheet,
    "curtain": curtain,
    "open_sleeve": open_sleeve,
    "crumpled_shell": crumpled_shell,
}
