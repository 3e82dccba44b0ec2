"""A session that receives a wrist turn a few frames at a time holds, once every frame is in,
the very cloud of one request with all of them; the turn coverage and the stopping rule."""

from __future__ import annotations

import numpy as np
import pytest

from model_export.sensor.upload import read_wire
from service.errors import InvalidCapture
from service.pipeline.capture import Capture
from service.pipeline.flow import Preprocessing, fuse_capture
from service.pipeline.session import PartialCapture, StoppingRule, turn_coverage_deg
from tests.conftest import SAMPLE_CAPTURE, sphere_capture

PREP = Preprocessing()


def _frames(cap: Capture, keep) -> Capture:
    keep = list(keep)
    return Capture(depth=cap.depth_m[keep], intrinsics=cap.intrinsics,
                   T_world_camera=cap.T_world_camera[keep],
                   T_world_gripper=cap.T_world_gripper[keep])  # fmt: skip


def _stream(cap: Capture, batch_sizes) -> PartialCapture:
    partial = PartialCapture(cap.intrinsics, PREP, PREP.region)
    start = 0
    for size in batch_sizes:
        frames = _frames(cap, range(start, min(start + size, cap.n_frames)))
        partial.extend(frames, partial.segment(frames))
        start += size
    assert start >= cap.n_frames
    return partial


def _scene_with_floor_and_table() -> Capture:
    from benchmarks.scene_latency import scene_capture

    return scene_capture(12)


@pytest.mark.parametrize("batches", [[1] * 40, [3, 7, 1, 29]])
def test_streaming_the_sample_gives_the_one_shot_cloud_bit_for_bit(batches):
    capture = read_wire(SAMPLE_CAPTURE)
    partial = _stream(capture, batches)
    assert partial.n_views == capture.n_frames
    assert np.array_equal(partial.fuse(), fuse_capture(capture, PREP))


@pytest.mark.slow
def test_streaming_a_scene_with_floor_wall_and_table_gives_the_one_shot_cloud():
    capture = _scene_with_floor_and_table()
    partial = _stream(capture, [1] * capture.n_frames)
    assert np.array_equal(partial.fuse(), fuse_capture(capture, PREP))


def test_a_refused_batch_leaves_the_session_unchanged():
    capture = sphere_capture(n_frames=8)
    partial = _stream(_frames(capture, range(4)), [4])
    before = (partial.n_views, partial.nbytes, partial.fuse())
    other = Capture(capture.depth_m[:1, :, :-2], capture.intrinsics.__class__(
        *(getattr(capture.intrinsics, f) for f in ("fx", "fy", "cx", "cy")),
        capture.intrinsics.width - 2, capture.intrinsics.height),
        capture.T_world_camera[:1], capture.T_world_gripper[:1])  # fmt: skip
    with pytest.raises(InvalidCapture, match="intrinsics"):
        partial.segment(other)
    assert (partial.n_views, partial.nbytes) == before[:2]
    assert np.array_equal(partial.fuse(), before[2])


def _turn(angles_deg) -> np.ndarray:
    T = np.tile(np.eye(4), (len(angles_deg), 1, 1))
    a = np.radians(angles_deg)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a)
    return T


def test_turn_coverage_is_the_circle_less_its_widest_gap():
    assert turn_coverage_deg(_turn([0])) == 0.0
    assert turn_coverage_deg(_turn(np.arange(36) * 10.0)) == pytest.approx(350.0)
    assert turn_coverage_deg(_turn([0, 90, 180])) == pytest.approx(180.0)
    assert turn_coverage_deg(_turn([30, -30])) == pytest.approx(60.0)  # across 0, any order
    assert turn_coverage_deg(_turn([0, 350, 10, 20])) == pytest.approx(30.0)


def test_the_stopping_rule_needs_both_the_turn_and_the_confidence():
    rule = StoppingRule(min_turn_deg=120.0, min_top_probability=0.7)
    assert rule.settled(130.0, 0.8)
    assert not rule.settled(110.0, 0.99)
    assert not rule.settled(300.0, 0.6)
    assert StoppingRule.from_manifest({}) == StoppingRule()
    raw = {"stopping_rule": {"min_turn_deg": 90, "min_top_probability": 0.5, "chosen_on": "x"}}
    assert StoppingRule.from_manifest(raw) == StoppingRule(90.0, 0.5, "x")
