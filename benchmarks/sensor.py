"""Milliseconds per rendered frame of the virtual sensor: python benchmarks/sensor.py.

"fast" is what `render_capture` does; "full cast" casts every pixel into every scene each frame.
"""

from __future__ import annotations

import os
import time

import numpy as np

from model_export.sensor.noise import SensorNoise
from model_export.sensor.render import _render
from model_export.sensor.rig import sample_rig

N_VIEWS = 36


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
    cores = len(os.sched_getaffinity(0))
    print(f"{N_VIEWS} views, {len(faces)} garment faces, {cores} cores (pin with taskset -c 0)")
    for mount in ("fixed", "arm"):
        for name, noise in (("noisy", SensorNoise()), ("noise-free", SensorNoise.none())):
            for path, full_cast in (("fast", False), ("full cast", True)):
                rng = np.random.default_rng(0)
                rig = sample_rig(rng, n_views=N_VIEWS, mount=mount, noise=noise)
                start = time.perf_counter()
                _render(vertices, faces, rig, rng, full_cast=full_cast)
                ms = 1000 * (time.perf_counter() - start) / rig.n_views
                label = f"{rig.width}x{rig.height} {mount:5s} {name:10s} {path:9s}"
                print(f"{label}: {ms:6.1f} ms per frame")


if __name__ == "__main__":
    main()
