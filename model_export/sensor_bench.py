"""Milliseconds per rendered frame of the virtual sensor: python -m model_export.sensor_bench."""

from __future__ import annotations

import time

import numpy as np

from model_export.sensor import render_capture, sample_rig
from model_export.sensor_noise import SensorNoise


def hanging_sheet(width_m=0.6, length_m=1.0, n_u=61, n_v=101) -> tuple[np.ndarray, np.ndarray]:
    """A wavy sheet hanging from the grasp point: (V, 3) float32 gripper frame, (F, 3) int32."""
    u, v = np.meshgrid(np.linspace(-width_m / 2, width_m / 2, n_u), np.linspace(0, -length_m, n_v))
    y = 0.05 * np.sin(6 * np.pi * u / width_m) * (-v / length_m)
    vertices = np.stack([u, y, v - 0.02], axis=-1).reshape(-1, 3).astype(np.float32)
    a = (np.arange(n_v - 1)[:, None] * n_u + np.arange(n_u - 1)[None, :]).ravel()
    faces = np.concatenate(
        [np.stack([a, a + 1, a + n_u], 1), np.stack([a + 1, a + n_u + 1, a + n_u], 1)]
    )
    return vertices, faces.astype(np.int32)


def main() -> None:
    vertices, faces = hanging_sheet()
    for width, height in ((640, 480), (320, 240)):
        for name, noise in (("noisy", SensorNoise()), ("noise-free", SensorNoise.none())):
            rng = np.random.default_rng(0)
            rig = sample_rig(rng, n_views=12, width=width, height=height, noise=noise)
            start = time.perf_counter()
            render_capture(vertices, faces, rig, rng)
            ms = 1000 * (time.perf_counter() - start) / rig.n_views
            print(f"{width}x{height} {name:10s}: {ms:6.1f} ms per frame ({len(faces)} faces)")


if __name__ == "__main__":
    main()
