"""Whatever a client sends, the answer is a JSON error with a code, never a 500."""

import io
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from service.api.app import create_app
from service.settings import Settings

json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=30,
)
meta_like = st.fixed_dictionaries(
    {},
    optional={
        "intrinsics": json_values,
        "depth_unit": st.sampled_from(["mm", "m", "cm"]) | json_values,
        "T_world_camera": json_values,
        "T_world_gripper": json_values,
        "region": json_values,
    },
)


@pytest.fixture(scope="module")
def client(tiny_bundle):
    with TestClient(
        create_app(Settings(bundle_dir=tiny_bundle)), raise_server_exceptions=False
    ) as c:
        yield c


def _npy(arr):
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    meta=meta_like,
    shape=st.lists(st.integers(0, 6), min_size=0, max_size=4),
    dtype=st.sampled_from(["uint16", "float32", "float64", "int8", "bool"]),
)
def test_random_meta_and_depth_never_cause_a_server_error(client, meta, shape, dtype):
    depth = np.zeros(shape, dtype=dtype)
    r = client.post(
        "/v1/classify", data={"meta": json.dumps(meta)}, files={"depth": ("d.npy", _npy(depth))}
    )
    assert r.status_code in (413, 415, 422), r.text
    body = r.json()
    assert isinstance(body["code"], str) and body["message"]


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    blob=st.binary(max_size=512),
    prefix=st.sampled_from([b"", b"\x93NUMPY", b"PK\x03\x04", b"\x89PNG\r\n\x1a\n", b"ply\n"]),
)
def test_random_bytes_as_depth_or_points_never_cause_a_server_error(client, blob, prefix):
    meta = {
        "intrinsics": {"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 4, "height": 4},
        "depth_unit": "mm",
        "T_world_camera": np.eye(4).tolist(),
        "T_world_gripper": [np.eye(4).tolist()],
    }
    r = client.post(
        "/v1/classify", data={"meta": json.dumps(meta)}, files={"depth": ("d.bin", prefix + blob)}
    )
    assert r.status_code in (415, 422), r.text
    r = client.post("/v1/classify/points", files={"points": ("p.bin", prefix + blob)})
    assert r.status_code in (415, 422), r.text


def test_a_region_too_large_to_fuse_cheaply_is_refused(client):
    meta = {
        "intrinsics": {"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 4, "height": 4},
        "depth_unit": "mm",
        "T_world_camera": np.eye(4).tolist(),
        "T_world_gripper": [np.eye(4).tolist()],
        "region": {"radius_m": 4.0},
    }
    r = client.post(
        "/v1/classify",
        data={"meta": json.dumps(meta)},
        files={"depth": ("d.npy", _npy(np.zeros((1, 4, 4), np.uint16)))},
    )
    assert r.status_code == 422 and "radius_m" in r.json()["message"]
