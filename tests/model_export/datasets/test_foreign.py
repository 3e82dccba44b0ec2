"""Third-party meshes hung by our solver, and the second rig profile (test sources only)."""

import numpy as np
import pytest

from model_export.datasets.foreign import (
    FOREIGN_ROOT,
    ForeignConfig,
    cloth_mesh,
    foreign_names,
    hang_foreign,
    load_foreign,
)
from model_export.garments.cloth import cloth_from_rest_shape
from model_export.garments.patterns import Fabric
from model_export.sensor.profiles import VIEWS_RANGE, drop_frames, second_rig
from model_export.sensor.rig import SensorRig, camera_poses
from service.pipeline.capture import Capture, Intrinsics

FABRIC = Fabric(bending_compliance_m_per_n=0.1, density_kg_per_m2=0.2, friction=0.4)
pytestmark = pytest.mark.skipif(not FOREIGN_ROOT.is_dir(), reason="shared/ is not beside the repo")


def _two_triangles(fold_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Two unit right triangles sharing the edge (0,0,0)-(0,1,0), folded by fold_deg."""
    a = np.radians(fold_deg)
    v = np.array([[0, 0, 0], [0, 1, 0], [1, 0, 0], [-np.cos(a), 0, np.sin(a)]], dtype=float)
    return v, np.array([[0, 1, 2], [0, 3, 1]])


def test_bending_rests_flat_whatever_the_modelled_fold():
    for fold in (0.0, 60.0, 120.0):
        v, f = _two_triangles(fold)
        cloth = cloth_from_rest_shape(v, f, FABRIC)
        # Unfolded about the shared edge, the far corners (1,0,0) and (-1,0,0) lie 2 apart.
        np.testing.assert_allclose(cloth.bend_rest_m, [2.0])
        np.testing.assert_allclose(sorted(cloth.edge_rest_m), sorted([1, 1, 1, 2**0.5, 2**0.5]))
        assert cloth.mass_kg.sum() == pytest.approx(2 * 0.5 * 0.2)


def test_every_foreign_mesh_is_remeshed_to_cloth_resolution_as_one_piece():
    for name in foreign_names():
        v, f = cloth_mesh(load_foreign(name), np.random.default_rng(0))
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        assert np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean() <= 0.03, name
        assert f.max() < len(v) and f.min() >= 0


@pytest.mark.slow
@pytest.mark.parametrize("grasp", ["random", "lowest"])
def test_a_foreign_towel_hangs_from_the_grasp_below_the_gripper(grasp):
    hung = hang_foreign(ForeignConfig("equibot_towel", "towel", grasp, seed=0))
    v = hung.vertices_gripper_m
    assert np.abs(v).min(axis=0).max() < 1e-6  # the pinned vertex is the origin
    assert v[:, 2].max() < 0.05 and v[:, 2].min() < -0.2
    assert hung.mean_stretch < 0.05


def test_the_second_rig_draws_inside_its_stated_ranges():
    for seed in range(20):
        rig, camera = second_rig(np.random.default_rng(seed), 0.8, 0.3)
        assert VIEWS_RANGE[0] <= rig.n_views <= VIEWS_RANGE[1]
        assert abs(rig.roll_rad) <= np.radians(20.0) + 1e-9
        assert 0.9 <= rig.distance_m <= 4.0 and 1.0 <= rig.gripper_height_m <= 1.9
        assert camera in ("kinect_v1_like", "kinect_v2_like", "realsense_like")


def test_a_rolled_camera_keeps_its_optical_axis_and_turns_its_image_axes():
    level, rolled = SensorRig(), SensorRig(roll_rad=np.radians(20.0))
    T0 = camera_poses(level, np.random.default_rng(0))[0]
    T1 = camera_poses(rolled, np.random.default_rng(0))[0]
    np.testing.assert_allclose(T0[:3, 2], T1[:3, 2], atol=1e-12)
    angle = np.degrees(np.arccos(np.clip(T0[:3, 0] @ T1[:3, 0], -1, 1)))
    assert angle == pytest.approx(20.0, abs=1e-6)


def test_dropped_frames_keep_their_order_and_at_least_six():
    n = 10
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n)
    cap = Capture(np.zeros((n, 2, 2), np.float32), Intrinsics(1, 1, 1, 1, 2, 2), T, T.copy())
    for seed in range(20):
        out = drop_frames(cap, np.random.default_rng(seed))
        kept = out.T_world_gripper[:, 0, 3]
        assert len(kept) >= 6 and np.all(np.diff(kept) > 0)
        np.testing.assert_array_equal(out.T_world_camera[:, 0, 3], kept)
