"""Synthetic hanging-garment captures, fused by the service's own pipeline.

    python -m model_export.datasets.garment_set --items-per-class 6 --configs-per-item 3 \
        --out data/cache/garments_first.npz

Each configuration is hung by the cloth solver, rendered by the virtual sensor (gripper, wall,
floor and noise in view) and fused exactly as the service fuses an uploaded capture; the fused
clouds are stored so that features can be recomputed for any encoder.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from model_export.garments.hanging import GARMENT_CLASSES, hang_garment, make_item
from model_export.sensor.render import frame_and_render
from service.pipeline.capture import Capture
from service.pipeline.flow import Preprocessing, fuse_capture


@dataclass(frozen=True)
class GarmentConfig:
    """One configuration: an item (class and seed) grasped one way, seen by one rig."""

    class_name: str
    item_seed: int
    grasp_mode: str
    config_seed: int
    n_views: int = 36
    width: int = 640
    height: int = 480

    @property
    def item_id(self) -> str:
        return f"{self.class_name}-{self.item_seed}"


def capture_of(config: GarmentConfig) -> Capture:
    """Hang, frame and render one configuration (deterministic in its seeds)."""
    item = make_item(config.class_name, config.item_seed)
    hung = hang_garment(item, config.grasp_mode, config.config_seed)
    rng = np.random.default_rng([config.config_seed, config.item_seed, 7])
    return frame_and_render(
        hung.vertices_gripper_m, hung.faces, config.n_views, config.width, config.height, rng
    )


GRASP_CYCLE = ("random", "lowest", "unfolding")


def first_batch(items_per_class: int, configs_per_item: int, seed: int) -> list[GarmentConfig]:
    """Unique items per class, each grasped in turn at random, lowest and unfolding points."""
    configs = []
    for ci, cls in enumerate(GARMENT_CLASSES):
        for i in range(items_per_class):
            item_seed = seed * 100_000 + ci * 1000 + i
            for j in range(configs_per_item):
                mode = GRASP_CYCLE[j % len(GRASP_CYCLE)]
                configs.append(GarmentConfig(cls, item_seed, mode, config_seed=j))
    return configs


def fuse_configs(
    configs: list[GarmentConfig], preprocessing: Preprocessing, out: Path
) -> dict[str, np.ndarray]:
    """Fuse every configuration, resuming from `out` if part of it exists."""
    done: dict[int, np.ndarray] = {}
    if out.exists():
        with np.load(out, allow_pickle=False) as old:
            for key in old["keys"]:
                done[int(key)] = old[f"cloud_{int(key)}"]
    started = time.time()
    for i, cfg in enumerate(tqdm(configs, desc="garments", mininterval=5)):
        if i in done:
            continue
        done[i] = fuse_capture(capture_of(cfg), preprocessing).astype(np.float16)
        if len(done) % 10 == 0 or i == len(configs) - 1:
            _save(out, configs, done)
    _save(out, configs, done)
    print(f"{len(configs)} configurations in {time.time() - started:.0f} s -> {out}")
    return {f"cloud_{k}": v for k, v in done.items()}


def _save(out: Path, configs: list[GarmentConfig], done: dict[int, np.ndarray]) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp.npz")
    clouds: dict[str, Any] = {f"cloud_{k}": v for k, v in done.items()}
    np.savez_compressed(
        tmp, keys=np.array(sorted(done)), configs=json.dumps([asdict(c) for c in configs]), **clouds
    )
    tmp.replace(out)


def load_set(path: Path) -> tuple[list[GarmentConfig], list[np.ndarray]]:
    """The configurations and fused clouds ((M, 3) float32, metres, gravity frame) of a set."""
    with np.load(path, allow_pickle=False) as data:
        configs = [GarmentConfig(**c) for c in json.loads(str(data["configs"]))]
        keys = [int(k) for k in data["keys"]]
        clouds = [data[f"cloud_{k}"].astype(np.float32) for k in keys]
    return [configs[k] for k in keys], clouds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--items-per-class", type=int, default=6)
    ap.add_argument("--configs-per-item", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("data/cache/garments_first.npz"))
    args = ap.parse_args()
    configs = first_batch(args.items_per_class, args.configs_per_item, args.seed)
    fuse_configs(configs, Preprocessing(), args.out)


if __name__ == "__main__":
    main()
