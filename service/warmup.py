"""Warm every stage once at start-up, so that the first robot's request is not the slow one.

A synthetic capture (an analytic sphere hanging below the gripper, four views of 160x120) is
sent through decode, segmentation (of millimetres and of metres), support planes, fusion,
sampling, neighbours, the encoder and the classifier before the service reports ready.

Where `GARMENT_WARM_UP_FULL_SIZE` asks for it, a capture of a robot's size follows on a request
thread (`service.api.warm`).
"""

from __future__ import annotations

import io
from dataclasses import replace

import numpy as np

from service.bundle import Bundle
from service.pipeline.capture import Capture, Intrinsics, validate_capture
from service.pipeline.flow import Timings, classify_cloud, fuse_capture

_INTRINSICS = Intrinsics(fx=140.0, fy=140.0, cx=79.5, cy=59.5, width=160, height=120)


def sphere_capture(
    n_views: int = 4, radius_m: float = 0.15, intrinsics: Intrinsics = _INTRINSICS
) -> Capture:
    """A sphere 0.35 m below a gripper 1.5 m up, 0.1 m off the wrist axis, seen 1 m away by a
    camera of `intrinsics`."""
    T_wc = np.eye(4)
    T_wc[:3, :3] = [[0, 0, -1], [1, 0, 0], [0, -1, 0]]  # optical axes: looking along -x
    T_wc[:3, 3] = [1.0, 0.0, 1.15]
    u, v = np.meshgrid(np.arange(intrinsics.width), np.arange(intrinsics.height))
    rays_c = np.stack([(u - intrinsics.cx) / intrinsics.fx,
                       (v - intrinsics.cy) / intrinsics.fy, np.ones(u.shape)], -1)  # fmt: skip
    rays_w = rays_c @ T_wc[:3, :3].T
    a = (rays_w**2).sum(-1)  # the same for every view
    frames, grippers = [], []
    for theta in 2 * np.pi * np.arange(n_views) / n_views:
        T_wg = np.eye(4)
        T_wg[:3, :3] = [[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0],
                        [0, 0, 1]]  # fmt: skip
        T_wg[:3, 3] = [0.0, 0.0, 1.5]
        centre = T_wg[:3, :3] @ [0.1, 0.0, -0.35] + T_wg[:3, 3]
        oc = T_wc[:3, 3] - centre
        b = 2 * rays_w @ oc
        disc = b**2 - 4 * a * (oc @ oc - radius_m**2)
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a)
        frames.append(np.where(disc >= 0, t, 0.0).astype(np.float32))
        grippers.append(T_wg)
    return validate_capture(np.stack(frames), intrinsics, T_wc, np.stack(grippers))


def warm_up(bundle: Bundle) -> Timings:
    """Run every stage once; returns the stages' times (the first call pays for the caches)."""
    buf = io.BytesIO()
    capture = sphere_capture()
    np.savez_compressed(buf, depth=(capture.depth_m * 1000).astype(np.uint16))
    with np.load(io.BytesIO(buf.getvalue())) as npz:
        millimetres = npz["depth"]
    # Segmentation is compiled once per kind of depth array: millimetres (as robots send them)
    # or metres, writable (a session's frames) or read-only (a request's stack is a view of its
    # body); a kind first met by a request cost it about a second.
    # The last kind's fusion, metres and writable, is the one whose stages are returned.
    kinds = ((millimetres, True), (millimetres, False), (capture.depth_m, False),
             (capture.depth_m, True))  # fmt: skip
    for depth, writable in kinds:
        frames = depth.copy()
        frames.setflags(write=writable)
        timings = Timings()
        points = fuse_capture(replace(capture, depth=frames), bundle.preprocessing,
                              timings=timings)  # fmt: skip
    classify_cloud(points, bundle.encoder, bundle.classifier, bundle.preprocessing, timings)
    return timings
