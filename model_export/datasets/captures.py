"""One garment configuration hung and seen: every family, solver and rig, in one place.

Families: ``sewn`` (flat patterns, `garments.hanging`; ``wide`` draws the domain-randomised
ranges) and ``rest_shape`` (`garments.rest_shapes`). The foreign meshes (`datasets.foreign`,
test only) are hung by the benchmark itself, so that nothing which builds training data can
reach them. Solvers: ``xpbd`` (the product's) and ``mass_spring``. Rigs: ``product``
(`sensor.render.frame_and_render`) and ``second`` (`sensor.profiles`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from model_export.datasets.garment_set import GarmentConfig
from model_export.garments.hanging import DEFAULT_SIM, hang_garment, make_item
from model_export.garments.mass_spring import SpringConfig, hang_with_springs
from model_export.garments.rest_shapes import hang_rest_mesh, rest_shape_garment
from model_export.garments.sketched import sketched_garment
from model_export.sensor.profiles import drop_frames, second_rig
from model_export.sensor.render import frame_and_render, render_capture
from service.pipeline.capture import Capture


def hang_config(
    g: GarmentConfig,
    solver: str = "xpbd",
    family: str = "sewn",
    wide: bool = False,
    max_frames: int | None = None,
    draw: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) float32 gripper-frame vertices and (F, 3) faces of the settled configuration;
    `max_frames` stops the solver early (a partially settled shape); `draw` 2 gives rest shapes
    the second draw's styles (`garments.rest_shapes.Style`). `family` "sketched" hangs an
    inflated sketch (`garments.sketched`) as the rest shapes are hung."""
    sim = DEFAULT_SIM if max_frames is None else replace(DEFAULT_SIM, max_frames=max_frames)
    if family in ("rest_shape", "sketched"):
        if family == "sketched":
            vertices, faces = sketched_garment(g.class_name, g.item_seed)
        else:
            vertices, faces = rest_shape_garment(g.class_name, g.item_seed, draw)
        rng = np.random.default_rng([g.item_seed, g.config_seed, 0x3E])
        shaped = hang_rest_mesh(vertices, faces, g.class_name, g.grasp_mode, rng, sim)
        return shaped.vertices_gripper_m, shaped.faces
    item = make_item(g.class_name, g.item_seed, wide=wide)
    if solver == "mass_spring":
        cfg = SpringConfig() if max_frames is None else SpringConfig(max_frames=max_frames)
        hung = hang_with_springs(item, g.grasp_mode, g.config_seed, cfg)
    else:
        hung = hang_garment(item, g.grasp_mode, g.config_seed, sim)
    return hung.vertices_gripper_m, hung.faces


def render_with(
    rig: str, vertices: np.ndarray, faces: np.ndarray, n_views: int, rng: np.random.Generator
) -> tuple[Capture, str]:
    """The capture of a hung mesh by the named rig, and the camera's name."""
    if rig == "product":
        return frame_and_render(vertices, faces, n_views, 640, 480, rng), "kinect_v1_product"
    length = float(max(0.2, -vertices[:, 2].min()))
    radius = float(max(0.1, np.sqrt((vertices[:, :2] ** 2).sum(1)).max()))
    drawn, camera = second_rig(rng, length, radius)
    return drop_frames(render_capture(vertices, faces, drawn, rng), rng), camera
