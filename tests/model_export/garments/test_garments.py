"""Garment synthesiser: sewing topology, hanging physics, determinism, variety."""

from __future__ import annotations

import numpy as np
import pytest

from model_export.garments.cloth import edge_strain
from model_export.garments.hanging import (
    GARMENT_CLASSES,
    UNFOLDING_LANDMARKS,
    _fold,
    hang_garment,
    make_item,
)
from model_export.garments.sewing import boundary_loops

STRETCH_TOL = 0.025  # mean |l / l0 - 1| of a settled garment
ABOVE_PIN_TOL_M = 0.02  # a fold may lie over the gripper by up to the cloth's contact distance

EXPECTED_OPENINGS = {
    "pants": {"waist", "leg_left", "leg_right"},
    "shorts": {"waist", "leg_left", "leg_right"},
    "shirt": {"neck", "hem", "sleeve_left", "sleeve_right"},
    "tshirt": {"neck", "hem", "sleeve_left", "sleeve_right"},
    "towel": {"hem"},
}


def _edge_face_counts(faces: np.ndarray) -> np.ndarray:
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0, return_counts=True)[1]


@pytest.mark.parametrize("class_name", GARMENT_CLASSES)
@pytest.mark.parametrize("item_seed", [0, 1, 2, 3, 4, 5])
def test_panels_sew_into_one_mesh_open_only_at_the_openings(class_name, item_seed):
    item = make_item(class_name, item_seed)
    loops = boundary_loops(item.faces)
    assert len(loops) == len(EXPECTED_OPENINGS[class_name])
    assert set(item.mesh.openings) == EXPECTED_OPENINGS[class_name]
    counts = _edge_face_counts(item.faces)
    assert counts.max() == 2  # no edge shared by three faces: seams welded, not stacked
    assert (counts == 1).sum() == sum(len(loop) for loop in loops)
    used = np.zeros(len(item.rest_vertices_m), dtype=bool)
    used[item.faces.ravel()] = True
    assert used.all()


def test_seam_vertices_are_shared_by_front_and_back_faces():
    item = make_item("tshirt", 0)
    front = item.faces[: len(item.faces) // 2]
    back = item.faces[len(item.faces) // 2 :]
    shared = np.intersect1d(front.ravel(), back.ravel())
    np.testing.assert_array_equal(shared, np.flatnonzero(item.mesh.panel == 2))
    assert len(shared) > 50


@pytest.mark.parametrize("class_name", ["pants", "shirt", "tshirt"])
def test_garment_resolution_is_a_few_thousand_vertices_at_two_centimetre_edges(class_name):
    item = make_item(class_name, 0)
    assert 1200 <= len(item.rest_vertices_m) <= 4500
    assert 0.02 <= item.mesh.edge_length_m <= 0.025
    assert 0.01 < np.median(item.cloth.edge_rest_m) < 0.03


def test_landmarks_lie_on_their_pattern_corners():
    item = make_item("shirt", 3)
    uv = item.mesh.uv_m
    for name, corner in item.pattern.corners.items():
        np.testing.assert_allclose(uv[item.mesh.landmarks[name]], item.pattern.outline_m[corner])


def test_different_item_seeds_give_different_sizes_within_realistic_ranges():
    heights = {c: [make_item(c, s).pattern.size_m()[1] for s in range(6)] for c in GARMENT_CLASSES}
    for class_name, h in heights.items():
        assert len(set(np.round(h, 6))) == 6, class_name
    assert all(0.9 <= h <= 1.1 for h in heights["pants"])
    assert all(0.35 <= h <= 0.55 for h in heights["shorts"])
    towel_sizes = [make_item("towel", s).pattern.size_m() for s in range(6)]
    assert all(0.3 <= w <= 0.7 and 0.5 <= h <= 1.4 for w, h in towel_sizes)


def test_folding_a_start_pose_keeps_edge_lengths():
    item = make_item("towel", 1)
    folded = _fold(item.rest_vertices_m, np.random.default_rng(4), radius_m=0.02)
    strain = np.abs(edge_strain(item.cloth, folded))
    assert np.abs(folded - item.rest_vertices_m).max() > 0.05
    assert strain.mean() < 0.005  # only chords across the rolled crease shorten, by < 10%
    assert strain.max() < 0.1


@pytest.mark.parametrize(
    ("class_name", "grasp_mode"),
    [("pants", "random"), ("tshirt", "lowest"), ("shirt", "unfolding"), ("towel", "random")],
)
def test_settled_garment_hangs_below_its_grasp_point_at_rest_length(class_name, grasp_mode):
    item = make_item(class_name, 2)
    hung = hang_garment(item, grasp_mode, config_seed=5)
    v = hung.vertices_gripper_m
    assert v.dtype == np.float32 and v.shape == item.rest_vertices_m.shape
    np.testing.assert_array_equal(v[hung.grasp_vertex], np.zeros(3, np.float32))
    assert v[:, 2].max() <= ABOVE_PIN_TOL_M
    height_m = item.pattern.size_m()[1]
    assert v[:, 2].min() < -0.5 * height_m  # it hangs, not lies in a heap at the gripper
    assert hung.mean_stretch < STRETCH_TOL
    assert hung.settled


def test_unfolding_grasp_holds_a_shoulder_or_a_waist_corner():
    for class_name in ("tshirt", "shorts"):
        item = make_item(class_name, 1)
        hung = hang_garment(item, "unfolding", config_seed=0)
        names = UNFOLDING_LANDMARKS[class_name]
        assert hung.grasp_vertex in {item.mesh.landmarks[n] for n in names}


@pytest.mark.parametrize("config_seed", [0, 1])
def test_a_towel_regrasped_at_its_lowest_point_hangs_from_a_corner(config_seed):
    item = make_item("towel", 3)
    hung = hang_garment(item, "lowest", config_seed=config_seed)
    grasp_uv = item.mesh.uv_m[hung.grasp_vertex]
    corner_distance_m = np.linalg.norm(item.pattern.outline_m - grasp_uv, axis=1).min()
    assert corner_distance_m < 0.05


def test_same_seeds_give_the_same_mesh_bit_for_bit():
    a = hang_garment(make_item("shorts", 7), "random", config_seed=11)
    b = hang_garment(make_item("shorts", 7), "random", config_seed=11)
    c = hang_garment(make_item("shorts", 7), "random", config_seed=12)
    assert a.vertices_gripper_m.tobytes() == b.vertices_gripper_m.tobytes()
    assert a.n_frames == b.n_frames and a.grasp_vertex == b.grasp_vertex
    assert not np.array_equal(a.vertices_gripper_m, c.vertices_gripper_m)


def test_unknown_class_and_grasp_mode_are_refused():
    with pytest.raises(ValueError, match="unknown garment class"):
        make_item("sock", 0)
    with pytest.raises(ValueError, match="unknown grasp mode"):
        hang_garment(make_item("towel", 0), "thrown", 0)
