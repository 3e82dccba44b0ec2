"""Captures as a robot makes them are accepted: dropped and duplicated frames, uneven wrist
steps, a turn of less than a full circle, a garment that swings a little between views."""

from __future__ import annotations

import numpy as np
import pytest

from service.pipeline.capture import Capture
from tests.conftest import sphere_capture
from tests.service.api.test_app import _meta, _mm, _npy


def _post(client, cap: Capture):
    return client.post("/v1/classify", data={"meta": _meta(cap)},
                       files={"depth": ("d.npy", _npy(_mm(cap)))})  # fmt: skip


def _frames(cap: Capture, keep) -> Capture:
    keep = list(keep)
    return Capture(depth=cap.depth_m[keep], intrinsics=cap.intrinsics,
                   T_world_camera=cap.T_world_camera[keep],
                   T_world_gripper=cap.T_world_gripper[keep])  # fmt: skip


@pytest.fixture(scope="module")
def full():
    return sphere_capture(n_frames=24)


@pytest.mark.parametrize(
    "keep",
    [
        [i for i in range(24) if i % 5 != 3],  # dropped frames
        [0, 0, 1, 2, 2, 2, 3, 4, 5, 6, 7, 8, 9, 10, 10, 11],  # duplicated frames
        [0, 1, 2, 4, 7, 11, 12, 13, 17, 23],  # uneven wrist steps
        list(range(0, 9)),  # a third of a turn
    ],
    ids=["dropped", "duplicated", "uneven", "third_of_a_turn"],
)
def test_an_imperfect_turn_is_answered(client, full, keep):
    r = _post(client, _frames(full, keep))
    assert r.status_code == 200, r.text
    assert r.json()["n_points_fused"] > 500


def test_a_garment_swinging_a_few_millimetres_between_views_is_answered(client):
    caps = [sphere_capture(n_frames=12, centre_gripper_m=(0.12 + 0.004 * np.sin(i), 0.0, -0.4))
            for i in range(12)]  # fmt: skip
    swinging = Capture(depth=np.stack([c.depth_m[i] for i, c in enumerate(caps)]),
                       intrinsics=caps[0].intrinsics, T_world_camera=caps[0].T_world_camera,
                       T_world_gripper=caps[0].T_world_gripper)  # fmt: skip
    still = _post(client, caps[0]).json()
    r = _post(client, swinging)
    assert r.status_code == 200, r.text
    # Fusion averages the swing: about as many surface points as the still capture.
    assert abs(r.json()["n_points_fused"] - still["n_points_fused"]) < 0.3 * still["n_points_fused"]
