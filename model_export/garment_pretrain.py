"""A garments-only pretraining corpus: fused synthetic garment clouds in the corpus format.

    python -m model_export.garment_pretrain --garments data/cache/garments_pretrain.npz \
        --out data/corpus/garments_only.npz

It lets the same `model_export.train` run train the same network on garments alone, the
baseline against which shape-corpus pretraining is judged (issue: evidence that it helps).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from model_export.bundle_build import GARMENT_CLASSES
from model_export.garment_set import load_set
from service.sampling import sample_cloud

N_POINTS = 2048


def to_corpus(garments: Path, out: Path, seed: int = 0, val_items_per_class: int = 1) -> None:
    """Resample every fused cloud to 2048 unit-ball points; hold out whole items for val."""
    configs, clouds = load_set(garments)
    rng = np.random.default_rng(seed)
    points = np.stack([sample_cloud(c, N_POINTS, rng) for c in clouds]).astype(np.float16)
    labels = np.array([GARMENT_CLASSES.index(c.class_name) for c in configs], dtype=np.int64)
    items = np.array([c.item_id for c in configs])
    is_val = np.zeros(len(configs), dtype=bool)
    for k in range(len(GARMENT_CLASSES)):
        held = sorted(set(items[labels == k]))[:val_items_per_class]
        is_val |= np.isin(items, held)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        out, points=points, labels=labels, is_val=is_val, class_names=np.array(GARMENT_CLASSES)
    )
    print(f"{len(configs)} garment clouds ({is_val.sum()} val) -> {out}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--garments", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    to_corpus(args.garments, args.out)


if __name__ == "__main__":
    main()
