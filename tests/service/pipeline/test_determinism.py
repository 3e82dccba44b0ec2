"""The answer is the same bits on every run and at every thread count: fusion (open3d fills its
voxel hash on parallel threads; the cloud is put in a canonical order), the encoder (ONNX
Runtime at 1 and 2 intra-op threads) and the classifier."""

from __future__ import annotations

import numpy as np

from model_export.sensor.upload import read_wire
from service.bundle import load_bundle
from service.pipeline.flow import classify_cloud, cloud_feature, fuse_capture
from service.settings import DEFAULT_BUNDLE
from tests.conftest import SAMPLE_CAPTURE


def test_fusion_features_and_probabilities_are_bit_identical_across_runs_and_threads():
    one, two = load_bundle(DEFAULT_BUNDLE, threads=1), load_bundle(DEFAULT_BUNDLE, threads=2)
    prep = one.preprocessing
    capture = read_wire(SAMPLE_CAPTURE)
    clouds = [fuse_capture(capture, prep) for _ in range(3)]
    assert all(np.array_equal(clouds[0], c) for c in clouds[1:])
    features = [cloud_feature(clouds[0], b.encoder, prep) for b in (one, two, one, two)]
    assert all(np.array_equal(features[0], f) for f in features[1:])
    answers = [classify_cloud(clouds[0], b.encoder, b.classifier, prep) for b in (one, two)]
    assert answers[0] == answers[1]


def test_segmentation_gathers_or_passes_over_the_crop_with_the_same_bits(monkeypatch):
    from service.pipeline import segment

    capture = read_wire(SAMPLE_CAPTURE)
    region = segment.Region()
    frames = list(zip(capture.depth_m, capture.T_world_camera, capture.T_world_gripper,
                      strict=True))[::6]  # fmt: skip

    def crops(share: float) -> list:
        monkeypatch.setattr(segment, "GATHER_BELOW", share)
        return [segment.segment_frame(d, capture.intrinsics, c, g, region) for d, c, g in frames]

    gathered, one_pass = crops(1.01), crops(0.0)
    assert all(c is not None for c in gathered)
    for a, b in zip(gathered, one_pass, strict=True):
        for name in ("depth_m", "rows", "cols", "points_m"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert a.n_valid == b.n_valid and a.intrinsics == b.intrinsics
