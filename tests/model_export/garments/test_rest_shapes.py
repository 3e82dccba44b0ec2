"""The 3-D rest-shape garment family: open surfaces with their openings, at cloth resolution."""

import numpy as np
import pytest

from model_export.garments.rest_shapes import (
    REST_SHAPE_CLASSES,
    Style,
    hang_rest_mesh,
    rest_shape_garment,
)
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


@pytest.mark.parametrize("class_name", list(OPENINGS))
@pytest.mark.parametrize("seed", [3, 4, 5, 6])
def test_the_second_draws_styles_keep_one_open_piece_with_its_openings(class_name, seed):
    v, f = rest_shape_garment(class_name, seed, draw=2)
    assert len(boundary_loops(f)) == OPENINGS[class_name]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    assert 0.012 < np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean() < 0.04
    assert v[:, 2].min() == pytest.approx(0.0) and np.unique(f).size == len(v)


def _style(class_name: str, seed: int) -> Style:
    rng = np.random.default_rng([seed, REST_SHAPE_CLASSES.index(class_name), 0x3F])
    return Style.draw(rng, class_name)


def test_dropped_arms_lower_the_sleeves_and_a_collar_stands_above_the_shoulders():
    seeds = range(40)
    drops = [s for s in seeds if np.degrees(_style("shirt", s).arm_drop_rad) > 30]
    level = [s for s in seeds if np.degrees(_style("shirt", s).arm_drop_rad) < 8]

    # The sleeve ends' height below the garment's top, as a share of its height.
    def sleeve_drop(seed: int, draw: int) -> float:
        v, _ = rest_shape_garment("shirt", seed, draw)
        ends = v[np.abs(v[:, 0]) > 0.9 * np.abs(v[:, 0]).max()]
        return float((v[:, 2].max() - ends[:, 2].mean()) / np.ptp(v[:, 2]))

    assert np.mean([sleeve_drop(s, 2) for s in drops[:3]]) > np.mean(
        [sleeve_drop(s, 2) for s in level[:3]]) + 0.1  # fmt: skip
    collared = next(s for s in seeds if _style("shirt", s).collar_m > 0.05)
    plain, _ = rest_shape_garment("shirt", collared, draw=1)
    styled, _ = rest_shape_garment("shirt", collared, draw=2)
    near_axis = lambda x: x[np.hypot(x[:, 0], x[:, 1]) < 0.15]  # noqa: E731
    # The same body and ease: the collar adds height at the neck only.
    assert np.ptp(near_axis(styled)[:, 2]) > np.ptp(near_axis(plain)[:, 2]) + 0.03


def test_the_first_draw_is_the_default_and_other_draws_are_refused():
    v1, f1 = rest_shape_garment("tshirt", 9)
    v2, f2 = rest_shape_garment("tshirt", 9, draw=1)
    assert np.array_equal(v1, v2) and np.array_equal(f1, f2)
    with pytest.raises(ValueError, match="unknown draw"):
        rest_shape_garment("tshirt", 9, draw=3)
