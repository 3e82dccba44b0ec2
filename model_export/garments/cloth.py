"""XPBD cloth hanging from one pinned vertex, compiled with numba.

Every substep: gravity and damping, the rigid spin about the pin's vertical axis removed
(torsional friction at the gripper; with one Gauss-Seidel pass in a fixed order the garment
would otherwise spin for ever), prediction, then one pass of compliant cross-edge bending,
particle self-collision with friction (neighbour pairs from a spatial hash rebuilt every few
substeps), hard edge-length constraints and a geodesic tether to the pin. Positions are in the
world frame (metres, z up) with the pin held fixed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from model_export.garments.patterns import Fabric
from model_export.garments.sewing import SewnMesh
from model_export.garments.xpbd import run_frames


@dataclass(frozen=True)
class SimConfig:
    """Time stepping, settling and contact parameters of the cloth solver."""

    frame_rate_hz: float = 60.0
    substeps: int = 5
    max_frames: int = 450
    min_frames: int = 30
    settle_speed_m_per_s: float = 0.05
    settle_frames: int = 8
    damping_per_s: float = 4.0
    collision_distance_m: float = 0.009
    rebuild_every_substeps: int = 5
    stretch_passes: int = 2
    gravity_m_per_s2: float = 9.81


@dataclass(frozen=True, eq=False)
class ClothModel:
    """Constraints and masses of one garment; all lengths in metres, rest state from the pattern."""

    mass_kg: np.ndarray  # (V,)
    edges: np.ndarray  # (E, 2) int64
    edge_rest_m: np.ndarray  # (E,)
    bend_pairs: np.ndarray  # (B, 2) int64, the far vertices of two faces sharing an edge
    bend_rest_m: np.ndarray  # (B,), distance with the two faces unfolded flat
    bend_compliance_m_per_n: np.ndarray  # (B,)
    uv_m: np.ndarray  # (V, 2)
    panel: np.ndarray  # (V,) int64
    friction: float


def _unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges (E, 2), and per edge-slot (3F,) its edge id and the face's opposite vertex."""
    half = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    opposite = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
    edges, inv = np.unique(np.sort(half, axis=1), axis=0, return_inverse=True)
    return edges.astype(np.int64), inv.ravel(), opposite.astype(np.int64)


def _flat_distance(uv: np.ndarray, e: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|uv[a] - uv[b]| with b reflected across edge e when both lie on one side (a sewn seam)."""
    p, q = uv[e[:, 0]], uv[e[:, 1]]
    d = q - p
    d = d / np.linalg.norm(d, axis=1, keepdims=True)

    def side(x: np.ndarray) -> np.ndarray:
        r = x - p
        return d[:, 0] * r[:, 1] - d[:, 1] * r[:, 0]

    pb = uv[b]
    same = np.sign(side(uv[a])) == np.sign(side(pb))
    r = pb - p
    along = np.sum(r * d, axis=1, keepdims=True) * d
    mirrored = p + 2.0 * along - r
    pb = np.where(same[:, None], mirrored, pb)
    return np.linalg.norm(uv[a] - pb, axis=1)


def build_cloth(mesh: SewnMesh, fabric: Fabric) -> ClothModel:
    """Masses from the face areas, stretch edges, cross-edge bending pairs with compliance."""
    faces = mesh.faces.astype(np.int64)
    uv = mesh.uv_m
    tri = uv[faces]
    area = 0.5 * np.abs(
        (tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
        - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0])
    )
    mass = np.zeros(len(uv))
    np.add.at(mass, faces.ravel(), np.repeat(area / 3.0, 3) * fabric.density_kg_per_m2)

    edges, slot_edge, opposite = _unique_edges(faces)
    rest = np.linalg.norm(uv[edges[:, 0]] - uv[edges[:, 1]], axis=1)
    order = np.argsort(slot_edge, kind="stable")
    sorted_edge = slot_edge[order]
    paired = np.flatnonzero(sorted_edge[1:] == sorted_edge[:-1])
    e_id = sorted_edge[paired]
    a, b = opposite[order[paired]], opposite[order[paired + 1]]
    bend_rest = _flat_distance(uv, edges[e_id], a, b)
    scale = np.minimum(mesh.bend_scale[a], mesh.bend_scale[b])
    return ClothModel(
        mass_kg=mass,
        edges=edges,
        edge_rest_m=rest,
        bend_pairs=np.column_stack([a, b]).astype(np.int64),
        bend_rest_m=bend_rest,
        bend_compliance_m_per_n=fabric.bending_compliance_m_per_n * scale,
        uv_m=np.ascontiguousarray(uv),
        panel=mesh.panel.astype(np.int64),
        friction=fabric.friction,
    )


def cloth_from_rest_shape(vertices_m: np.ndarray, faces: np.ndarray, fabric: Fabric) -> ClothModel:
    """The solver's constraints for a 3-D rest shape: edge lengths and masses from the shape,
    cross-edge bending towards flat (the two triangles unfolded about their shared edge)."""
    faces = faces.astype(np.int64)
    tri = vertices_m[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    mass = np.zeros(len(vertices_m))
    np.add.at(mass, faces.ravel(), np.repeat(area / 3.0, 3) * fabric.density_kg_per_m2)
    mass = np.maximum(mass, 1e-6)
    half = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    opposite = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
    edges, slot = np.unique(np.sort(half, axis=1), axis=0, return_inverse=True)
    slot = slot.ravel()
    rest = np.linalg.norm(vertices_m[edges[:, 0]] - vertices_m[edges[:, 1]], axis=1)
    order = np.argsort(slot, kind="stable")
    paired = np.flatnonzero(slot[order][1:] == slot[order][:-1])
    e = edges[slot[order][paired]]
    a, b = opposite[order[paired]], opposite[order[paired + 1]]
    p, q = vertices_m[e[:, 0]], vertices_m[e[:, 1]]
    axis = (q - p) / np.linalg.norm(q - p, axis=1, keepdims=True)

    def along_and_height(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = x - p
        t = np.sum(r * axis, axis=1)
        return t, np.linalg.norm(r - t[:, None] * axis, axis=1)

    ta, ha = along_and_height(vertices_m[a])
    tb, hb = along_and_height(vertices_m[b])
    n = len(vertices_m)
    # Distinct far-apart uv: no pair is excused from self-collision for being close at rest
    # (remeshed edges are longer than the contact distance).
    uv = np.column_stack([np.arange(n, dtype=np.float64), np.zeros(n)])
    return ClothModel(
        mass_kg=mass,
        edges=edges.astype(np.int64),
        edge_rest_m=rest,
        bend_pairs=np.column_stack([a, b]).astype(np.int64),
        bend_rest_m=np.hypot(ta - tb, ha + hb),
        bend_compliance_m_per_n=np.full(len(a), fabric.bending_compliance_m_per_n),
        uv_m=uv,
        panel=np.zeros(n, dtype=np.int64),
        friction=fabric.friction,
    )


def geodesic_from(model: ClothModel, vertex: int) -> np.ndarray:
    """(V,) rest distance along the cloth from ``vertex``, metres (edges and bending shortcuts)."""
    n = len(model.mass_kg)
    pairs = np.concatenate([model.edges, model.bend_pairs])
    length = np.concatenate([model.edge_rest_m, model.bend_rest_m])
    graph = coo_matrix((length, (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
    return dijkstra(graph, directed=False, indices=vertex)


def edge_strain(model: ClothModel, positions_m: np.ndarray) -> np.ndarray:
    """(E,) relative edge-length error l / l0 - 1."""
    e = model.edges
    length = np.linalg.norm(positions_m[e[:, 0]] - positions_m[e[:, 1]], axis=1)
    return length / model.edge_rest_m - 1.0


def settle_hanging(
    model: ClothModel, positions_m: np.ndarray, pin: int, sim: SimConfig
) -> tuple[np.ndarray, int, bool]:
    """Hold ``pin`` where it is and simulate until the cloth is still or ``sim.max_frames``.

    Parameters
    ----------
    positions_m : (V, 3) float64, metres, world frame (z up); not modified.
    pin : vertex index held by the gripper.

    Returns
    -------
    positions_m : (V, 3) float64, metres, world frame, settled.
    n_frames : frames simulated.
    settled : the max vertex speed stayed below ``sim.settle_speed_m_per_s``.
    """
    x = np.array(positions_m, dtype=np.float64)
    inv_mass = 1.0 / model.mass_kg
    inv_mass[pin] = 0.0
    tether = geodesic_from(model, pin)
    n_frames, settled = run_frames(
        x,
        np.zeros_like(x),
        model.mass_kg,
        inv_mass,
        pin,
        model.edges,
        model.edge_rest_m,
        model.bend_pairs,
        model.bend_rest_m,
        model.bend_compliance_m_per_n,
        tether,
        model.uv_m,
        model.panel,
        model.friction,
        1.0 / (sim.frame_rate_hz * sim.substeps),
        sim.substeps,
        sim.max_frames,
        sim.min_frames,
        sim.settle_speed_m_per_s,
        sim.settle_frames,
        sim.damping_per_s,
        sim.collision_distance_m,
        sim.rebuild_every_substeps,
        sim.stretch_passes,
        sim.gravity_m_per_s2,
    )
    return x, int(n_frames), bool(settled)
