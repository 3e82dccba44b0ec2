import numpy as np
import pytest

from service.errors import InvalidCapture
from service.pipeline.capture import Intrinsics, validate_capture

INTR = Intrinsics(fx=100.0, fy=100.0, cx=16.0, cy=12.0, width=32, height=24)


def _poses(n):
    return np.tile(np.eye(4), (n, 1, 1))


def test_a_fixed_camera_pose_is_broadcast_to_every_frame():
    cap = validate_capture(np.ones((3, 24, 32), np.float32), INTR, np.eye(4), _poses(3))
    assert cap.T_world_camera.shape == (3, 4, 4)


def test_nan_depth_becomes_invalid_zero():
    d = np.ones((1, 24, 32), np.float32)
    d[0, 0, 0] = np.nan
    cap = validate_capture(d, INTR, np.eye(4), _poses(1))
    assert cap.depth_m[0, 0, 0] == 0.0 and cap.depth_m[0, 1, 1] == 1.0


@pytest.mark.parametrize(
    ("depth", "Tc", "Tg", "needle"),
    [
        (np.ones((2, 24, 32), np.float32), np.eye(4), _poses(3), "T_world_gripper holds 3"),
        (np.ones((2, 24, 32), np.float32), _poses(3), _poses(2), "T_world_camera holds 3"),
        (np.ones((2, 20, 32), np.float32), np.eye(4), _poses(2), "intrinsics say 32x24"),
        (np.ones((24, 32), np.float32), np.eye(4), _poses(1), "[N, H, W]"),
        (np.ones((1, 24, 32), np.float64), np.eye(4), _poses(1), "float32"),
        (np.ones((1, 24, 32), np.float32), np.eye(4) * 2, _poses(1), "not a rigid transform"),
        (np.ones((1, 24, 32), np.float32), np.eye(3), _poses(1), "4x4"),
    ],
)
def test_inconsistent_captures_are_refused_with_a_reason(depth, Tc, Tg, needle):
    with pytest.raises(InvalidCapture, match=needle.replace("[", r"\[").replace("]", r"\]")):
        validate_capture(depth, INTR, Tc, Tg)


def test_a_reflection_is_not_a_rigid_transform():
    T = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(InvalidCapture, match="rigid"):
        validate_capture(np.ones((1, 24, 32), np.float32), INTR, T, _poses(1))


def _far(n: int) -> np.ndarray:
    T = _poses(n)
    T[:, 0, 3] = 1e6
    return T


@pytest.mark.parametrize(
    ("intr", "Tg", "needle"),
    [
        (Intrinsics(fx=1e-300, fy=100.0, cx=16.0, cy=12.0, width=32, height=24), _poses(1),
         "fx and fy must lie between"),
        (Intrinsics(fx=100.0, fy=1e9, cx=16.0, cy=12.0, width=32, height=24), _poses(1),
         "fx and fy must lie between"),
        (Intrinsics(fx=100.0, fy=100.0, cx=-1e7, cy=12.0, width=32, height=24), _poses(1),
         "principal point"),
        (INTR, _far(1), "more than 1000 m away"),
    ],
)  # fmt: skip
def test_intrinsics_and_poses_that_would_overflow_the_arithmetic_are_refused(intr, Tg, needle):
    with pytest.raises(InvalidCapture, match=needle):
        validate_capture(np.ones((1, 24, 32), np.float32), intr, np.eye(4), Tg)


def test_depths_beyond_any_sensors_range_are_invalid_pixels():
    d = np.ones((1, 24, 32), np.float32)
    d[0, 0, :3] = (3e38, 25.0, 19.0)
    cap = validate_capture(d, INTR, np.eye(4), _poses(1))
    assert cap.depth_m[0, 0, :3].tolist() == [0.0, 0.0, 19.0]


def test_millimetres_convert_in_one_pass_to_the_same_bits_as_cast_then_multiply():
    from service.pipeline.capture import depth_mm_to_m

    every = np.arange(65536, dtype=np.uint16).reshape(1, 256, 256)
    reference = every.astype(np.float32) * np.float32(0.001)
    assert np.array_equal(depth_mm_to_m(every).view(np.uint32), reference.view(np.uint32))


@pytest.mark.parametrize("farthest_mm", [19_000, 20_000, 20_001, 65_535])
def test_millimetre_depth_is_kept_as_sent_and_gives_the_full_checks_result(farthest_mm):
    from service.pipeline.capture import MAX_DEPTH_MM, depth_mm_to_m

    intr = Intrinsics(fx=100.0, fy=100.0, cx=128.0, cy=128.0, width=256, height=256)
    mm = (np.arange(65536).reshape(1, 256, 256) % (farthest_mm + 1)).astype(np.uint16)
    metres = depth_mm_to_m(mm)
    full = validate_capture(metres, intr, np.eye(4), _poses(1)).depth_m
    kept = validate_capture(mm, intr, np.eye(4), _poses(1))
    assert kept.depth.dtype == np.uint16  # half the memory of metres
    assert np.array_equal(full.view(np.uint32), kept.depth_m.view(np.uint32))
    assert np.array_equal(full[0].view(np.uint32), kept.frame_m(0).view(np.uint32))
    assert (
        depth_mm_to_m(np.uint16(MAX_DEPTH_MM)) <= 20.0 < depth_mm_to_m(np.uint16(MAX_DEPTH_MM + 1))
    )
    assert bool((metres > 20.0).any()) == bool((full != metres).any())  # some were cut, or none
