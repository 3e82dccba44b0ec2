"""Throughput of the garment synthesiser on one core: ``python benchmarks/cloth.py``.

Prints configurations per minute for one process and the figure for two processes (one per
core, assuming they do not slow each other). Set NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from model_export.garments.hanging import GARMENT_CLASSES, GRASP_MODES, hang_garment, make_item


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--configs-per-class", type=int, default=6)
    parser.add_argument("--processes", type=int, default=2)
    args = parser.parse_args()
    hang_garment(make_item("shorts", 999), "random", 0)  # numba compile or cache load
    total_s, n = 0.0, 0
    for class_name in GARMENT_CLASSES:
        times, frames, stretch, verts, settled = [], [], [], 0, 0
        for k in range(args.configs_per_class):
            t0 = time.perf_counter()
            item = make_item(class_name, k)
            hung = hang_garment(item, GRASP_MODES[k % len(GRASP_MODES)], k)
            times.append(time.perf_counter() - t0)
            frames.append(hung.n_frames)
            stretch.append(hung.mean_stretch)
            verts += len(hung.vertices_gripper_m)
            settled += hung.settled
        total_s += sum(times)
        n += len(times)
        print(
            f"{class_name:7s} {np.mean(times):5.2f} s/config  {np.mean(frames):5.0f} frames  "
            f"{verts / len(times):5.0f} vertices  settled {settled}/{len(times)}  "
            f"mean |l/l0-1| {np.mean(stretch):.4f} (max {np.max(stretch):.4f})"
        )
    per_min = 60.0 * n / total_s
    print(f"one process: {per_min:.1f} configs/min; {args.processes} processes: "
          f"{per_min * args.processes:.1f} configs/min")  # fmt: skip


if __name__ == "__main__":
    main()
