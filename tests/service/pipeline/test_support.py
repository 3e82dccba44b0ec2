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
from service.pipeline.flow import (
    Preprocessing,
    classify_cloud,
    fuse_capture,
    fuse_segmented,
    segment_and_cut,
    segment_capture,
)
from service.pipeline.support import cut_support, find_support_planes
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


def _reference_crops(capture, prep, floor_z_m=None):
    crops = segment_capture(capture, prep.region)
    planes = find_support_planes(crops, floor_z_m, prep.support)
    return [cut_support(c, planes, prep.support.margin_m) for c in crops], planes


def _assert_same_crops(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert (x is None) == (y is None)
        if x is not None:
            for name in ("depth_m", "rows", "cols", "points_m", "origin_m"):
                assert np.array_equal(getattr(x, name), getattr(y, name)), name
            assert x.n_valid == y.n_valid and x.intrinsics == y.intrinsics


@pytest.mark.slow
@pytest.mark.parametrize(
    ("prep", "floor_z_m", "empty_frame"),
    [(PREP, None, None), (PREP, 0.0, None), (NO_SUPPORT, 0.0, None), (PREP, None, 4),
     (PREP, None, 3)],
    ids=["floor-and-wall-found", "floor-sent-and-searched", "floor-sent-only",
         "an-unpooled-frame-empty", "a-pooled-frame-empty"],
)  # fmt: skip
def test_cutting_supports_while_segmenting_gives_the_reference_paths_bits(
    tshirt, prep, floor_z_m, empty_frame
):
    # Floor and wall inside the region. The search pools frames 0, 3, 6, 10, 13 and 17 of 18:
    # with a frame that sees nothing, the pooled frames differ and the reference path is taken.
    capture = _capture(tshirt, 1.1, 1.6, 2.2, wall_m=0.35)
    if empty_frame is not None:
        capture.depth_m[empty_frame] = 0.0
    reference, ref_planes = _reference_crops(capture, prep, floor_z_m)
    crops, planes = segment_and_cut(capture, prep.region, prep.support, floor_z_m)
    assert planes == ref_planes
    kinds = {p.kind for p in planes}
    assert "floor" in kinds and ("vertical" in kinds) == prep.support.enabled
    _assert_same_crops(crops, reference)
    assert sum(c is None for c in crops) == int(empty_frame is not None)
    fast = fuse_capture(capture, prep, floor_z_m=floor_z_m)
    slow = fuse_segmented(reference, capture.T_world_camera, capture.T_world_gripper, prep,
                          planes=ref_planes)  # fmt: skip
    np.testing.assert_array_equal(fast, slow)


@pytest.mark.parametrize("max_points", [50, 400, 10_000])
def test_the_pooled_points_are_the_draw_from_every_crop_moved_to_the_world(max_points):
    """Only the drawn points are moved to the world frame: the same draw, the same bits, as
    moving every crop's points and drawing from their concatenation."""
    from service.pipeline.capture import Intrinsics
    from service.pipeline.segment import Crop
    from service.pipeline.support import SupportSettings, _pooled_points

    rng = np.random.default_rng(1)
    crops = []
    for n in (120, 0, 333, 7):
        points = rng.normal(0.0, 0.3, (n, 3)).astype(np.float32)
        crops.append(Crop(np.zeros(n, np.float32), Intrinsics(1.0, 1.0, 1.0, 1.0, 2, 2), n,
                          np.zeros(n, np.int64), np.zeros(n, np.int64), points,
                          rng.normal(0.0, 1.0, 3)))  # fmt: skip
    s = SupportSettings(max_points=max_points, seed=3)
    everything = np.concatenate([c.points_m + c.origin_m for c in crops])
    if len(everything) > max_points:
        draw = np.random.default_rng(3).choice(len(everything), max_points, replace=False)
        everything = everything[np.sort(draw)]
    pooled = _pooled_points(crops, s)
    assert pooled.dtype == np.float64
    np.testing.assert_array_equal(pooled, everything)
