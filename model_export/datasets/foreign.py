"""Garments that other people designed: the third-party meshes in ``../shared/foreign-garments``.

TEST ONLY. These meshes are never fitted on and never used to choose anything (the cross-design
benchmark checks that no capture of them reaches a fit). They are read at run time from
``shared/`` and never committed into this project.

Each mesh is a 3-D rest shape (modelled around a body, not sewn from flat panels). It is scaled
(sizes), remeshed to cloth resolution, given a fabric from our own ranges
(`model_export.garments.patterns.sample_fabric`) and hung by our XPBD solver from a random point
or regrasped at its lowest point. Ranges, stated once:

- size: every garment scaled by 0.85-1.15 (children's to large adult); the towel, a 0.2 m
  square in its source, to a long side of 0.3-1.5 m with aspect 1-3;
- remeshing: midpoint subdivision until the mean edge is <= 3 cm; close vertices welded (5 mm)
  so that a garment modelled in pieces hangs as one;
- bending rest state: flat (cloth has no memory of the body it was modelled on).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d

from model_export.garments.rest_shapes import REST_GRASPS, HungRestShape, hang_rest_mesh

FOREIGN_ROOT = Path(__file__).resolve().parents[3] / "shared" / "foreign-garments"
GARMENT_SCALE_RANGE = (0.85, 1.15)
TOWEL_SIDE_RANGE_M = (0.3, 1.5)
TOWEL_ASPECT_RANGE = (1.0, 3.0)
MAX_MEAN_EDGE_M = 0.03
WELD_DISTANCE_M = 0.005
FOREIGN_GRASPS = REST_GRASPS


@dataclass(frozen=True)
class ForeignMesh:
    """One third-party garment at rest: (V, 3) float64 metres, z up, lowest point at z = 0."""

    name: str
    label: str
    vertices_m: np.ndarray
    faces: np.ndarray


@dataclass(frozen=True)
class ForeignConfig:
    """One hanging configuration of a foreign mesh: its size, fabric and grasp come from seed."""

    name: str
    label: str
    grasp_mode: str
    seed: int

    @property
    def item_id(self) -> str:
        return f"foreign-{self.name}"


def foreign_names(root: Path = FOREIGN_ROOT) -> list[str]:
    """The meshes' names, in the order of the folder's index."""
    return [entry["name"] for entry in json.loads((root / "index.json").read_text())]


def load_foreign(name: str, root: Path = FOREIGN_ROOT) -> ForeignMesh:
    with np.load(root / f"{name}.npz", allow_pickle=False) as npz:
        return ForeignMesh(
            name=name,
            label=str(npz["label"]),
            vertices_m=npz["vertices_m"].astype(np.float64),
            faces=npz["faces"].astype(np.int64),
        )


def _mean_edge_m(vertices: np.ndarray, faces: np.ndarray) -> float:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return float(np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1).mean())


def cloth_mesh(mesh: ForeignMesh, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Scale the rest shape to a drawn size and remesh it for the solver: (V, 3), (F, 3) int32."""
    v = mesh.vertices_m.copy()
    if mesh.label == "towel":
        side = rng.uniform(*TOWEL_SIDE_RANGE_M)
        aspect = rng.uniform(*TOWEL_ASPECT_RANGE)
        extent = np.maximum(np.ptp(v, axis=0), 1e-9)
        v[:, 0] *= side / aspect / extent[0]
        v[:, 2] *= side / extent[2]
    else:
        v *= rng.uniform(*GARMENT_SCALE_RANGE)
    tri = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v),
                                    o3d.utility.Vector3iVector(mesh.faces))  # fmt: skip
    tri = tri.merge_close_vertices(WELD_DISTANCE_M)
    tri.remove_degenerate_triangles()
    tri.remove_duplicated_triangles()
    tri.remove_unreferenced_vertices()
    while _mean_edge_m(np.asarray(tri.vertices), np.asarray(tri.triangles)) > MAX_MEAN_EDGE_M:
        tri = tri.subdivide_midpoint(number_of_iterations=1)
    return np.asarray(tri.vertices, dtype=np.float64), np.asarray(tri.triangles, dtype=np.int32)


def hang_foreign(config: ForeignConfig, root: Path = FOREIGN_ROOT) -> HungRestShape:
    """Size, remesh, dress in a fabric and hang one foreign mesh, deterministic in its seed."""
    mesh = load_foreign(config.name, root)
    rng = np.random.default_rng([config.seed, FOREIGN_GRASPS.index(config.grasp_mode), 0xF0])
    vertices, faces = cloth_mesh(mesh, rng)
    return hang_rest_mesh(vertices, faces, mesh.label, config.grasp_mode, rng)
