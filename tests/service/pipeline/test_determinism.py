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
