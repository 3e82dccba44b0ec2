"""int8 dynamic quantisation of the encoder: a pure function of the float32 file, the same
interface, features close to the float32 encoder's and the same bits on every thread count."""

import numpy as np

from model_export.training.quantize import quantize_encoder
from service.bundle import sha256_file
from service.pipeline.encoder import OnnxEncoder
from service.pipeline.neighbours import knn_indices
from tests.conftest import REPO

ENCODER = REPO / "bundles" / "paper" / "encoder.onnx"


def _clouds(n: int = 3, points: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    clouds = rng.normal(size=(n, points, 3)).astype(np.float32)
    clouds /= np.linalg.norm(clouds, axis=2).max(axis=1)[:, None, None]
    return clouds, np.stack([knn_indices(c, 8) for c in clouds])


def test_quantising_twice_writes_the_same_bytes_and_a_smaller_file(tmp_path):
    a = quantize_encoder(ENCODER, tmp_path / "a.onnx")
    b = quantize_encoder(ENCODER, tmp_path / "b.onnx")
    assert sha256_file(a) == sha256_file(b)
    assert a.stat().st_size < ENCODER.stat().st_size / 3


def test_the_int8_encoder_keeps_the_interface_and_moves_features_little(tmp_path):
    int8 = quantize_encoder(ENCODER, tmp_path / "int8.onnx")
    points, knn = _clouds()
    full = OnnxEncoder(ENCODER, threads=1).features(points, knn)
    small = OnnxEncoder(int8, threads=1).features(points, knn)
    assert small.shape == full.shape == (3, 512)
    moved = np.linalg.norm(small - full, axis=1) / np.linalg.norm(full, axis=1)
    assert np.all(moved < 0.05)
    assert np.all(moved > 0)  # it is a different network, not a copy


def test_the_int8_encoder_gives_the_same_bits_on_one_and_two_threads(tmp_path):
    int8 = quantize_encoder(ENCODER, tmp_path / "int8.onnx")
    points, knn = _clouds()
    one = OnnxEncoder(int8, threads=1).features(points, knn)
    two = OnnxEncoder(int8, threads=2).features(points, knn)
    again = OnnxEncoder(int8, threads=2).features(points, knn)
    assert np.array_equal(one, two) and np.array_equal(two, again)


def test_the_default_bundle_serves_the_paper_encoder_int8_quantised():
    import json

    import onnx

    default = REPO / "bundles" / "default"
    manifest = json.loads((default / "bundle.json").read_text())
    encoder = manifest["provenance"]["encoder"]
    assert encoder["float32_sha256"] == sha256_file(ENCODER)
    assert "int8" in encoder["quantized"]
    ops = {node.op_type for node in onnx.load(str(default / "encoder.onnx")).graph.node}
    assert {"DynamicQuantizeLinear", "MatMulInteger"} <= ops
    points, knn = _clouds()
    served = OnnxEncoder(default / "encoder.onnx", threads=1).features(points, knn)
    full = OnnxEncoder(ENCODER, threads=1).features(points, knn)
    moved = np.linalg.norm(served - full, axis=1) / np.linalg.norm(full, axis=1)
    assert np.all(moved < 0.05) and np.all(moved > 0)
