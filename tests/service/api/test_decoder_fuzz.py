"""Every decoder, fed mutated real payloads, fails only with the project's own error types."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from service.api.decode import (
    DepthPart,
    _load_npy,
    capture_from_wire,
    decode_depth,
    decode_points,
    parse_meta,
)
from service.errors import ServiceError
from tests.conftest import SAMPLE_CAPTURE

FUZZ = settings(max_examples=120, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])  # fmt: skip


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def _npz(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, depth=arr)
    return buf.getvalue()


def _png(frame: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(frame).save(buf, format="PNG")
    return buf.getvalue()


def _ply(points: np.ndarray) -> bytes:
    head = f"ply\nformat ascii 1.0\nelement vertex {len(points)}\nproperty float x\n" \
           "property float y\nproperty float z\nend_header\n"  # fmt: skip
    return (head + "".join(f"{x} {y} {z}\n" for x, y, z in points)).encode()


def _pcd(points: np.ndarray) -> bytes:
    head = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
            f"WIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(points)}\n"
            "DATA ascii\n")  # fmt: skip
    return (head + "".join(f"{x} {y} {z}\n" for x, y, z in points)).encode()


RNG = np.random.default_rng(0)
DEPTH = (RNG.integers(500, 3000, size=(3, 24, 32))).astype(np.uint16)
POINTS = RNG.normal(size=(50, 3)).astype(np.float32)
PAYLOADS = {
    "npy": _npy(DEPTH),
    "npz": _npz(DEPTH),
    "png": _png(DEPTH[0]),
    "points_npy": _npy(POINTS),
    "ply": _ply(POINTS),
    "pcd": _pcd(POINTS),
}


@st.composite
def mutated(draw, payload: bytes) -> bytes:
    """A payload with some bytes flipped, a span cut out or repeated, or the tail cut off."""
    data = bytearray(payload)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "cut", "repeat", "truncate", "insert"]))
        if not data:
            break
        i = draw(st.integers(0, len(data) - 1))
        if kind == "flip":
            data[i] = draw(st.integers(0, 255))
        elif kind == "cut":
            del data[i : i + draw(st.integers(1, 64))]
        elif kind == "repeat":
            data[i:i] = data[i : i + draw(st.integers(1, 64))] * draw(st.integers(1, 8))
        elif kind == "truncate":
            del data[i:]
        else:
            data[i:i] = draw(st.binary(min_size=1, max_size=32))
    return bytes(data)


def _only_our_errors(call):
    """The call's result, or None when it refused with one of the project's errors (anything
    else fails the test)."""
    try:
        return call()
    except ServiceError:
        return None


@pytest.mark.parametrize("kind", ["npy", "npz", "png"])
def test_a_mutated_depth_part_gives_a_service_error_or_a_stack(kind):
    @FUZZ
    @given(data=mutated(PAYLOADS[kind]), unit=st.sampled_from(["mm", "m"]))
    def check(data, unit):
        stack = _only_our_errors(lambda: decode_depth([DepthPart(f"d.{kind}", data)], unit))
        if stack is not None:
            # millimetres are kept as sent (uint16), metres are float32
            assert stack.ndim == 3 and stack.dtype == (np.uint16 if unit == "mm" else np.float32)

    check()


@pytest.mark.parametrize("kind", ["points_npy", "ply", "pcd"])
def test_a_mutated_point_cloud_part_gives_a_service_error_or_a_cloud(kind):
    @FUZZ
    @given(data=mutated(PAYLOADS[kind]))
    def check(data):
        cloud = _only_our_errors(lambda: decode_points(DepthPart("p", data)))
        if cloud is not None:
            assert cloud.ndim == 2 and cloud.shape[1] == 3 and cloud.dtype == np.float32
            assert np.isfinite(cloud).all()

    check()


def test_mutated_meta_json_gives_a_service_error_or_a_capture():
    meta = (SAMPLE_CAPTURE / "meta.json").read_bytes()
    n = len(json.loads(meta)["T_world_gripper"])
    info = json.loads(meta)["intrinsics"]
    depth = np.full((n, info["height"], info["width"]), 1500, np.uint16)
    parts = [DepthPart("d.npy", _npy(depth))]

    @FUZZ
    @given(data=mutated(meta))
    def check(data):
        capture = _only_our_errors(lambda: capture_from_wire(parse_meta(data), parts))
        if capture is not None:
            assert capture.depth_m.shape == depth.shape

    check()


@pytest.mark.parametrize(
    "arr",
    [
        np.arange(60, dtype=np.uint16).reshape(3, 4, 5),
        np.asfortranarray(np.arange(60, dtype=np.float32).reshape(3, 4, 5)),
        np.arange(20, dtype=">f4").reshape(4, 5),
        np.zeros((0, 4, 5), np.uint16),
    ],
    ids=["uint16", "fortran-order", "big-endian", "no-frame"],
)
def test_an_npy_part_is_read_in_place_as_np_load_reads_it(arr):
    data = _npy(arr) + b"trailing bytes are ignored, as np.load ignores them"
    read, loaded = _load_npy(data), np.load(io.BytesIO(data))
    assert read.dtype == loaded.dtype and read.shape == loaded.shape
    np.testing.assert_array_equal(read, loaded)
