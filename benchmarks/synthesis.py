"""Synthesis speed of the replicas: ``python benchmarks/synthesis.py [--per-class 2]``.

Hangs a few configurations of every class of every dataset in this process (one core; run it
with OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1), prints seconds per configuration and configs/min,
and extrapolates the full run from the datasets' class mix, on one core and on two processes.
Prints figures, asserts nothing.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import numpy as np

from model_export.datasets.replicas import DATASETS, replica_configs
from model_export.datasets.store import hang_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--per-class", type=int, default=2, help="configurations per class and set")
    ap.add_argument("--workers", type=int, default=2, help="processes for the extrapolation")
    args = ap.parse_args()
    hang_config(replica_configs("random_grasp")[-1])  # numba compile or cache load, not timed
    full_s = 0.0
    timed = 0
    timed_s = 0.0
    for dataset in DATASETS:
        configs = replica_configs(dataset)
        by_class = defaultdict(list)
        for c in configs:
            by_class[c.class_name].append(c)
        for class_name, group in by_class.items():
            # Spread over the class's items and grasp points rather than the first few.
            picks = np.linspace(0, len(group) - 1, args.per_class).round().astype(int)
            seconds = []
            for i in picks:
                t = time.perf_counter()
                hung = hang_config(group[int(i)])
                seconds.append(time.perf_counter() - t)
            mean_s = float(np.mean(seconds))
            full_s += mean_s * len(group)
            timed += len(seconds)
            timed_s += sum(seconds)
            print(
                f"{dataset:16s} {class_name:7s} {mean_s:5.2f} s/config "
                f"({hung.vertices_gripper_m.shape[0]} vertices, {len(group)} configs)"
            )
    n_full = sum(len(replica_configs(d)) for d in DATASETS)
    print(f"measured: {timed} configurations, {60.0 * timed / timed_s:.1f} configs/min on one core")
    print(
        f"full replicas ({n_full} configurations, {60.0 * n_full / full_s:.1f} configs/min with "
        f"their class mix): {full_s / 60:.1f} min on one core, "
        f"~{full_s / 60 / args.workers:.1f} min on {args.workers} processes "
        "(ideal scaling; less if the cores are shared)"
    )


if __name__ == "__main__":
    main()
