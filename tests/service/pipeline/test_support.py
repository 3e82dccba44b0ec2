"""Support planes: a floor, or a wall, inside the region is cut away before fusion."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from model_export.garments.hanging import hang_garment, make_item
from model_export.sensor.render import render_capture
from model_export.sensor.rig import SensorRig
from model_export.sensor.scene import SceneLayout
from service.bundle import load_bundle
from service.pipeline.flow import Preprocessing, classify_cloud, fuse_capture
from tests.conftest import DEFAULT_BUNDLE

PREP = Preprocessing()
NO_SUPPORT = replace(PREP, support=replace(PREP.support, enabled=False))


def _chamfer_m(a: np.ndarray, b: np.ndarray) -> float:
    return 0.5 * float(cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())


@pytest.fixture(scope="module")
def tshirt():
    hung = hang_garment(make_item("tshirt", 5), "random", 1)
    return hung.vertices_gripper_m, hung.faces


def _capture(mesh, gripper_height_m, camera_height_m, distance_m, wall_m=1.0):
    rig = SensorRig(n_views=18, distance_m=distance_m, camera_height_m=camera_height_m,
                    gripper_height_m=gripper_height_m, aim_below_gripper_m=0.45,
                    scene=SceneLayout(table=False, wall_behind_axis_m=wall_m))  # fmt: skip
    return render_capture(*mesh, rig, np.random.default_rng(0))


@pytest.fixture(scope="module")
def clear_cell(tshirt):
    """Gripper 1.85 m up: the floor lies below the region, the wall behind it."""
    return fuse_capture(_capture(tshirt, 1.85, 1.6, 1.8), PREP)


@pytest.mark.slow
def test_a_floor_inside_the_region_is_cut_and_the_answer_stays(tshirt, clear_cell):
    # Gripper 1.1 m up, camera 0.5 m above it and farther: the floor is well in view, in region.
    capture = _capture(tshirt, 1.1, 1.6, 2.2)
    cut = fuse_capture(capture, PREP)
    kept = fuse_capture(capture, NO_SUPPORT)
    assert _chamfer_m(cut, clear_cell) < 0.005
    assert _chamfer_m(kept, clear_cell) > 0.05  # without the cut the floor is fused as cloth
    bundle = load_bundle(DEFAULT_BUNDLE, threads=1)
    args = (bundle.encoder, bundle.classifier, bundle.preprocessing)
    assert classify_cloud(cut, *args).label == classify_cloud(clear_cell, *args).label


@pytest.mark.slow
def test_a_floor_height_sent_by_the_client_is_cut_without_detection(tshirt, clear_cell):
    capture = _capture(tshirt, 1.1, 1.6, 2.2)
    cut = fuse_capture(capture, NO_SUPPORT, floor_z_m=0.0)
    assert _chamfer_m(cut, clear_cell) < 0.005


@pytest.mark.slow
def test_a_wall_inside_the_region_is_cut(tshirt, clear_cell):
    capture = _capture(tshirt, 1.85, 1.6, 1.8, wall_m=0.35)
    assert _chamfer_m(fuse_capture(capture, PREP), clear_cell) < 0.005
    assert _chamfer_m(fuse_capture(capture, NO_SUPPORT), clear_cell) > 0.02


@pytest.mark.slow
@pytest.mark.parametrize(("class_name", "grasp"), [("towel", "random"), ("pants", "lowest")])
def test_a_flat_hanging_garment_is_not_taken_for_a_support(class_name, grasp):
    hung = hang_garment(make_item(class_name, 11), grasp, 0)
    capture = _capture((hung.vertices_gripper_m, hung.faces), 1.95, 1.6, 2.0)
    np.testing.assert_array_equal(fuse_capture(capture, PREP), fuse_capture(capture, NO_SUPPORT))
