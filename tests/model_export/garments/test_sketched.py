"""The sketched garment family: simple outlines, one open piece per garment with its openings,
inflated front and back that meet at the seams, and hung by the product's solver."""

import numpy as np
import pytest

from model_export.garments.rest_shapes import hang_rest_mesh
from model_export.garments.sewing import boundary_loops
from model_export.garments.sketched import (
    SKETCH_CLASSES,
    SLEEVE_STYLES,
    _simple,
    sketch_outline,
    sketched_garment,
)

OPENINGS = {"pants": 3, "shorts": 3, "shirt": 4, "tshirt": 4, "towel": 1}  # waist+legs, ...


@pytest.mark.parametrize("class_name", SKETCH_CLASSES)
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_each_garment_is_one_open_piece_with_its_openings(class_name, seed):
    v, f = sketched_garment(class_name, seed)
    assert len(boundary_loops(f)) == OPENINGS[class_name]
    assert np.unique(f).size == len(v) and v[:, 2].min() == pytest.approx(0.0)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    assert 0.012 < np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean() < 0.05


def test_front_and_back_bulge_apart_and_a_towel_stays_flat():
    v, _ = sketched_garment("tshirt", 5)
    assert np.ptp(v[:, 1]) > 0.05  # inflated: a body, not two flat panels
    towel, _ = sketched_garment("towel", 5)
    assert np.ptp(towel[:, 1]) == pytest.approx(0.0)


def test_the_outlines_are_simple_and_draw_every_sleeve_style():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert _simple(square) and not _simple(square[::-1])  # clockwise is refused
    assert not _simple(np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]))  # a bow tie
    for c in SKETCH_CLASSES:
        for s in range(10):
            assert _simple(sketch_outline(c, np.random.default_rng(s)).outline_m)
    # The three styles differ in the corners they name: raglan has no shoulder, batwing's
    # armpit is low on the body.
    kinds = set()
    for s in range(30):
        p = sketch_outline("tshirt", np.random.default_rng(s))
        armpit = p.outline_m[p.corners["armpit_right"], 1] / np.ptp(p.outline_m[:, 1])
        kinds.add(("shoulder_right" in p.corners, bool(armpit < 0.5)))
    assert len(kinds) >= 3 and len(SLEEVE_STYLES) == 3


def test_shirts_reach_further_than_tshirts_and_pants_hang_longer_than_shorts():
    width = {c: np.mean([np.ptp(sketched_garment(c, s)[0][:, 0]) for s in range(6)])
             for c in ("shirt", "tshirt")}  # fmt: skip
    height = {c: np.mean([np.ptp(sketched_garment(c, s)[0][:, 2]) for s in range(6)])
              for c in ("pants", "shorts")}  # fmt: skip
    assert width["shirt"] > width["tshirt"] and height["pants"] > height["shorts"] + 0.3


def test_a_sketch_hangs_from_its_grasp():
    v, f = sketched_garment("shorts", 4)
    hung = hang_rest_mesh(v, f, "shorts", "lowest", np.random.default_rng(0))
    x = hung.vertices_gripper_m
    assert np.abs(x).min(axis=0).max() < 1e-6 and x[:, 2].max() < 0.05
    assert hung.mean_stretch < 0.05
