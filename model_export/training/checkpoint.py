"""Loading a training checkpoint (`model_export.training.train` writes them) as a network."""

from __future__ import annotations

from pathlib import Path

import torch

from model_export.training.network import KnnNet, NetworkConfig


def load_encoder(checkpoint: Path) -> tuple[KnnNet, dict]:
    """The network from a training checkpoint, and the training state it records."""
    ckpt = torch.load(checkpoint, weights_only=False, map_location="cpu")
    names = ckpt["class_names"]
    net = KnnNet(NetworkConfig(n_classes=len(names)))
    if "model" in ckpt:
        net.load_state_dict(ckpt["model"])
    else:
        net.encoder.load_state_dict(ckpt["encoder"])
    return net.eval(), ckpt["state"]
