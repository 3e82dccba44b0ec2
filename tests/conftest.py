"""Shared fixtures: a small, honestly built bundle for HTTP-behaviour tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from service.pipeline.capture import Capture, Intrinsics

REPO = Path(__file__).resolve().parent.parent
DEFAULT_BUNDLE = REPO / "bundles" / "default"
SAMPLE_CAPTURE = REPO / "samples" / "capture"


@pytest.fixture(scope="session")
def tiny_bundle(tmp_path_factory) -> Path:
    """A bundle of an untrained encoder and an SVM fitted to random features.

    It makes no claim about garments: HTTP tests check behaviour, not accuracy.
    """
    import torch

    from model_export.bundles.svm import fit_svm
    from model_export.bundles.write import write_bundle
    from model_export.garments.hanging import GARMENT_CLASSES
    from model_export.training.network import KnnNet, NetworkConfig
    from model_export.training.onnx_export import export_encoder
    from service.pipeline.flow import Preprocessing

    out = tmp_path_factory.mktemp("bundle")
    torch.manual_seed(0)
    net = KnnNet(NetworkConfig(n_classes=5)).eval()
    onnx = export_encoder(net.encoder, out / "encoder.onnx")
    rng = np.random.default_rng(0)
    labels = np.repeat(np.array(GARMENT_CLASSES), 12)
    features = rng.normal(size=(len(labels), 512)).astype(np.float32)
    groups = np.tile(np.arange(4), len(labels) // 4) + 10 * np.repeat(np.arange(5), 12)
    fit = fit_svm(features, labels, groups, grid=(0.1,))
    write_bundle(
        out, onnx, fit.estimator, Preprocessing(), {"note": "test fixture"}, "tiny-test-bundle"
    )
    return out


def sphere_capture(
    n_frames: int = 12, radius_m: float = 0.15, centre_gripper_m=(0.12, 0.0, -0.4)
) -> Capture:
    """An off-axis sphere rigidly attached below the gripper, seen by a fixed camera while the
    wrist turns, rendered analytically (exact depth) at 160x120."""
    w, h = 160, 120
    intr = Intrinsics(fx=142.5, fy=142.5, cx=79.5, cy=59.5, width=w, height=h)
    grip = np.array([0.0, 0.0, 1.5])
    eye = np.array([1.2, 0.0, 1.2])
    forward = grip + [0.0, 0.0, -0.4] - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    T_wc = np.eye(4)
    T_wc[:3, :3] = np.stack([right, down, forward], axis=1)
    T_wc[:3, 3] = eye
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    ones = np.ones_like(uu, dtype=float)
    rays_c = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, ones], -1)
    rays_w = rays_c @ T_wc[:3, :3].T
    frames, T_wg = [], []
    for i in range(n_frames):
        th = 2 * np.pi * i / n_frames
        T = np.eye(4)
        T[:3, :3] = [[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]]
        T[:3, 3] = grip
        T_wg.append(T)
        centre = T[:3, :3] @ np.asarray(centre_gripper_m) + grip
        oc = eye - centre
        a = (rays_w**2).sum(-1)
        b = 2 * (rays_w @ oc)
        c = oc @ oc - radius_m**2
        disc = b**2 - 4 * a * c
        t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
        # depth is z in the optical frame; rays_c has z = 1, so the ray parameter is the depth
        frames.append(np.where(disc >= 0, t, 0.0).astype(np.float32))
    return Capture(
        depth=np.stack(frames),
        intrinsics=intr,
        T_world_camera=np.repeat(T_wc[None], n_frames, axis=0),
        T_world_gripper=np.array(T_wg),
    )
