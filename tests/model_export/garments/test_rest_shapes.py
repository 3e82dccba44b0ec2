"""The 3-D rest-shape garment family: open surfaces with their openings, at cloth resolution."""

import numpy as np
import pytest

from model_export.garments.rest_shapes import hang_rest_mesh, rest_shape_garment
from model_export.garments.sewing import boundary_loops

OPENINGS = {"pants": 3, "shorts": 3, "shirt": 4, "tshirt": 4, "towel": 1}  # waist+legs, ...


@pytest.mark.parametrize("class_name", list(OPENINGS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_each_garment_is_one_open_piece_with_its_openings(class_name, seed):
    v, f = rest_shape_garment(class_name, seed)
    assert len(boundary_loops(f)) == OPENINGS[class_name]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    assert 0.018 < np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean() < 0.032
    assert v[:, 2].min() == pytest.approx(0.0) and np.unique(f).size == len(v)


def test_shirts_have_longer_sleeves_than_tshirts_and_pants_longer_legs_than_shorts():
    width = {c: np.mean([np.ptp(rest_shape_garment(c, s)[0][:, 0]) for s in range(4)])
             for c in ("shirt", "tshirt")}  # fmt: skip
    height = {c: np.mean([np.ptp(rest_shape_garment(c, s)[0][:, 2]) for s in range(4)])
              for c in ("pants", "shorts")}  # fmt: skip
    assert width["shirt"] > width["tshirt"] and height["pants"] > height["shorts"]


def test_a_hung_rest_shape_hangs_from_its_grasp():
    v, f = rest_shape_garment("tshirt", 4)
    hung = hang_rest_mesh(v, f, "tshirt", "lowest", np.random.default_rng(0))
    x = hung.vertices_gripper_m
    assert np.abs(x).min(axis=0).max() < 1e-6 and x[:, 2].max() < 0.05
    assert hung.mean_stretch < 0.04
