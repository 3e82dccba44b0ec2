"""A garments-only pretraining corpus in the shape-corpus format, from the replica meshes.

    python -m model_export.datasets.garment_corpus --replicas data/replicas \
        --out data/corpus/garments_only.npz

Every stored replica configuration (settled garment mesh) gives 2048 surface points sampled by
area, normalised like every corpus shape, labelled with its garment class. The same
`model_export.training.train` run then trains the same network on garments alone: the baseline
against which shape-corpus pretraining is judged. Its items are disjoint from the garment evaluation
set of `model_export.evaluation.pretraining`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from tqdm import tqdm

from model_export.corpus.meshes import Mesh
from model_export.corpus.sampling import sample_surface
from model_export.datasets.replicas import read_manifest
from model_export.datasets.store import load_mesh
from model_export.garments.hanging import GARMENT_CLASSES
from service.pipeline.sampling import normalise_unit_ball

N_POINTS = 2048


def to_corpus(replicas: Path, out: Path, seed: int = 0, val_items_per_class: int = 1) -> None:
    """Sample every stored replica mesh; hold out whole items for validation."""
    configs = read_manifest(replicas / "manifest.jsonl")
    rng = np.random.default_rng(seed)
    points, labels, items = [], [], []
    for cfg in tqdm(configs, desc="garment meshes", mininterval=5):
        try:
            vertices, faces = load_mesh(cfg, replicas)
        except (KeyError, FileNotFoundError):
            continue
        mesh = Mesh(vertices.astype(np.float64), faces.astype(np.int64))
        points.append(normalise_unit_ball(sample_surface(mesh, N_POINTS, rng)))
        labels.append(GARMENT_CLASSES.index(cfg.class_name))
        items.append(f"{cfg.dataset}/{cfg.item_id}")
    labels_a = np.array(labels, dtype=np.int64)
    items_a = np.array(items)
    is_val = np.zeros(len(labels_a), dtype=bool)
    for k in range(len(GARMENT_CLASSES)):
        held = sorted(set(items_a[labels_a == k]))[:val_items_per_class]
        is_val |= np.isin(items_a, held)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        out,
        points=np.stack(points).astype(np.float16),
        labels=labels_a,
        is_val=is_val,
        class_names=np.array(GARMENT_CLASSES),
    )
    print(f"{len(labels_a)} garment shapes ({is_val.sum()} val) -> {out}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--replicas", type=Path, default=Path("data/replicas"))
    ap.add_argument("--out", type=Path, default=Path("data/corpus/garments_only.npz"))
    args = ap.parse_args()
    to_corpus(args.replicas, args.out)


if __name__ == "__main__":
    main()
