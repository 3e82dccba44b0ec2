"""The answer is the same bits on every run and at every thread count: fusion (open3d fills its
voxel hash on parallel threads; the cloud is put in a canonical order), the encoder (ONNX
Runtime at 1 and 2 intra-op threads) and the classifier."""

from __future__ import annotations

import numpy as np
import pytest

from model_export.sensor.upload import read_wire
from service.bundle import load_bundle
from service.pipeline.capture import depth_mm_to_m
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


def _numpy_region_pixels(depth, scale, box, ray_x, ray_y, R, t, bounds, planes):
    """The region test and the planes' cut as numpy's whole-array expressions (the form
    segmentation had before it was compiled): the reference the compiled pass must match bit
    for bit. Millimetres are converted as `Capture.frame_m` converts them."""
    u0, v0, u1, v1 = box
    crop = depth_mm_to_m(depth[v0:v1, u0:u1]) if depth.dtype == np.uint16 else depth[v0:v1, u0:u1]
    assert scale == (np.float32(0.001) if depth.dtype == np.uint16 else 1.0)
    z_near, z_far, radius2, top, bottom, ball2 = bounds
    in_range = (crop >= z_near) & (crop <= z_far)
    dx, dy, dz = (crop * (R[i, 0] * ray_x[None, :] + (R[i, 1] * ray_y[:, None] + R[i, 2])) + t[i]
                  for i in range(3))  # fmt: skip
    radial2 = dx * dx + dy * dy
    keep = in_range & (radial2 <= radius2) & (dz <= top) & (dz >= bottom)
    keep &= (radial2 + dz * dz) > ball2
    n_region = int(np.count_nonzero(keep))
    for n_x, n_y, n_z, shift, band, horizontal in planes:
        height = (n_x * dx + n_y * dy) + (n_z * dz + shift)
        keep &= (np.abs(height) if horizontal else height) > band
    rows, cols = np.nonzero(keep)
    points = np.stack([dx[rows, cols], dy[rows, cols], dz[rows, cols]], axis=1)
    return crop[rows, cols], rows, cols, points, n_region


@pytest.mark.parametrize("source", ["sample", "scene", "scene-mm"])
def test_compiled_segmentation_gives_numpys_bits(monkeypatch, source):
    """The service's path (`segment_and_cut`: region test and plane cut in one compiled pass)
    against numpy on every frame it segments: on the sample, and on a scene whose floor, wall
    and table reach into the region, in metres and in millimetres."""
    from dataclasses import replace

    from benchmarks.scene_latency import _mm, scene_capture
    from service.pipeline import segment
    from service.pipeline.flow import segment_and_cut

    capture = read_wire(SAMPLE_CAPTURE) if source == "sample" else scene_capture(18)
    if source == "scene-mm":
        capture = replace(capture, depth=_mm(capture))
    if source == "sample":
        assert capture.depth.dtype == np.uint16
    prep = load_bundle(DEFAULT_BUNDLE, threads=1).preprocessing
    calls: list = []
    kernel = segment._region_pixels

    def both(*args):
        compiled = kernel(*args)
        calls.append((args[-1].shape[0], compiled, _numpy_region_pixels(*args)))
        return compiled

    monkeypatch.setattr(segment, "_region_pixels", both)
    crops, planes = segment_and_cut(capture, prep.region, prep.support)
    assert all(c is not None for c in crops)
    if source != "sample":
        # The pooled frames twice: for the search, then with the planes' cut like every frame.
        assert {p.kind for p in planes} >= {"floor", "vertical"}
        assert len(calls) == capture.n_frames + prep.support.frames
        assert sum(n_planes > 0 for n_planes, _, _ in calls) == capture.n_frames
    else:
        assert len(calls) == capture.n_frames
    for _, compiled, reference in calls:
        assert compiled[0].size > 1000 and compiled[4] >= compiled[0].size
        for a, b in zip(compiled, reference, strict=True):
            assert np.asarray(a).dtype == np.asarray(b).dtype and np.array_equal(a, b)


def test_the_encoder_without_its_memory_pattern_gives_the_planned_runs_bits():
    """`OnnxEncoder` turns ONNX Runtime's memory pattern off (less memory held): the features
    of a batch of draws are the bits of a session that plans its memory, at 1 and 2 threads."""
    import onnxruntime as ort

    from service.pipeline.encoder import OnnxEncoder

    path = DEFAULT_BUNDLE / "encoder.onnx"
    options = ort.SessionOptions()
    options.intra_op_num_threads = 2
    assert options.enable_mem_pattern  # ONNX Runtime's default, the reference here
    planned = ort.InferenceSession(str(path), sess_options=options,
                                   providers=["CPUExecutionProvider"])  # fmt: skip
    rng = np.random.default_rng(3)
    for threads in (1, 2):
        encoder = OnnxEncoder(path, threads=threads)
        for batch in (4, 1, 4):
            points = rng.normal(0.0, 0.4, (batch, 1024, 3)).astype(np.float32)
            knn = rng.integers(0, 1024, (batch, 1024, encoder.k))
            (reference,) = planned.run(["feature"], {"points": points, "knn": knn})
            np.testing.assert_array_equal(encoder.features(points, knn), reference)
