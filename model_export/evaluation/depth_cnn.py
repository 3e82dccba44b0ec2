"""A per-view depth-image CNN with majority voting, after the dCNN of Mariolis et al. 2015.

Each view's segmented depth crop (`model_export.evaluation.clouds.view_crops`) is classified on
its own by a small CNN (3 convolutional and 3 fully connected layers, as [9]); a sequence's label
is the majority vote of its views. The CNN is trained from scratch inside every protocol fold on
the training items only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from model_export.evaluation.protocol import ProtocolResult, protocol_folds, score_folds

DEPTH_RANGE_M = 0.5  # relative depths are clipped to +-0.5 m, about a garment's thickness swing


@dataclass(frozen=True)
class DepthCnnSettings:
    """Training of the per-view CNN; views are subsampled by the strides to bound the cost.

    At about 3.3 ms per view and step on one core, the defaults train a random-grasp fold
    (570 sequences x 15 views x 4 epochs) in about 2 minutes.
    """

    epochs: int = 4
    batch_size: int = 64
    learning_rate: float = 1e-3
    train_views_stride: int = 6
    test_views_stride: int = 1
    seed: int = 0
    threads: int = 1


class DepthCnn(nn.Module):
    """Conv(16,5)-Conv(32,5)-Conv(64,3), each BN+ReLU+max-pool, then FC(128)-FC(64)-FC(c)."""

    def __init__(self, n_classes: int, crop_px: int = 64) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for c_in, c_out, kernel in ((2, 16, 5), (16, 32, 5), (32, 64, 3)):
            layers += [
                nn.Conv2d(c_in, c_out, kernel, padding=kernel // 2),
                nn.BatchNorm2d(c_out),
                nn.ReLU(),
                nn.MaxPool2d(2),
            ]
        side = crop_px // 8
        self.features = nn.Sequential(*layers)
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(64 * side * side, 128),
            nn.ReLU(),
            nn.Dropout(0.3),
            nn.Linear(128, 64),
            nn.ReLU(),
            nn.Linear(64, n_classes),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 2, S, S) float32 -> (B, c) logits."""
        return self.head(self.features(x))


def crop_tensor(view_depth_m: np.ndarray) -> torch.Tensor:
    """(V, S, S) float16 relative depths (NaN = none) -> (V, 2, S, S): depth/0.5 m and mask."""
    depth = np.asarray(view_depth_m, dtype=np.float32)
    mask = np.isfinite(depth)
    scaled = np.clip(np.nan_to_num(depth, nan=0.0), -DEPTH_RANGE_M, DEPTH_RANGE_M) / DEPTH_RANGE_M
    return torch.from_numpy(np.stack([scaled, mask.astype(np.float32)], axis=1))


def _views(sequences: list[np.ndarray], stride: int) -> list[np.ndarray]:
    """Every stride-th view of each sequence, without the views that show no garment."""
    out = []
    for s in sequences:
        s = s[::stride]
        out.append(s[np.isfinite(s.astype(np.float32)).any(axis=(1, 2))])
    return out


def train_cnn(
    sequences: list[np.ndarray], labels: np.ndarray, n_classes: int, settings: DepthCnnSettings
) -> DepthCnn:
    """Train on the views of the given sequences (labels are class indices, one per sequence)."""
    torch.manual_seed(settings.seed)
    views = _views(sequences, settings.train_views_stride)
    x = torch.cat([crop_tensor(v) for v in views])
    y = torch.from_numpy(np.repeat(labels, [len(v) for v in views]).astype(np.int64))
    model = DepthCnn(n_classes, crop_px=x.shape[-1])
    optimiser = torch.optim.Adam(model.parameters(), lr=settings.learning_rate)
    loss_fn = nn.CrossEntropyLoss()
    generator = torch.Generator().manual_seed(settings.seed)
    model.train()
    for _ in range(settings.epochs):
        order = torch.randperm(len(y), generator=generator)
        for start in range(0, len(y), settings.batch_size):
            idx = order[start : start + settings.batch_size]
            if len(idx) < 2:  # batch norm needs two samples
                continue
            batch = x[idx]
            # A hanging garment seen mirrored is as plausible as the original.
            flip = torch.rand(len(idx), generator=generator) < 0.5
            batch[flip] = batch[flip].flip(-1)
            optimiser.zero_grad()
            loss_fn(model(batch), y[idx]).backward()
            optimiser.step()
    return model.eval()


def vote(model: DepthCnn, sequence: np.ndarray, stride: int) -> int:
    """Majority vote of the views' predictions; ties go to the largest summed log-probability."""
    (views,) = _views([sequence], stride)
    if len(views) == 0:
        raise ValueError("the sequence has no view that shows the garment")
    with torch.no_grad():
        log_p = torch.log_softmax(model(crop_tensor(views)), dim=1).numpy()
    votes = np.bincount(log_p.argmax(1), minlength=log_p.shape[1])
    tied = np.flatnonzero(votes == votes.max())
    return int(tied[np.argmax(log_p.sum(0)[tied])])


@dataclass(frozen=True)
class DepthCnnRun:
    """The protocol result and the training cost, seconds per fold and per view-epoch."""

    result: ProtocolResult
    train_s_per_fold: tuple[float, ...]
    train_views_per_fold: tuple[int, ...]


def depth_cnn_protocol(
    sequences: list[np.ndarray],
    labels: np.ndarray,
    items: np.ndarray,
    classes: tuple[str, ...],
    settings: DepthCnnSettings,
) -> DepthCnnRun:
    """Leave one garment per class out: train on the other items' views, vote on the held-out.

    Parameters
    ----------
    sequences : S arrays (V, crop, crop) float16 of relative depth crops, one per configuration.
    labels, items : (S,) class names and item ids.
    """
    torch.set_num_threads(settings.threads)
    index = np.array([classes.index(c) for c in labels])
    truths, preds, seconds, counts = [], [], [], []
    folds = protocol_folds(labels, items)
    for fold, test in enumerate(tqdm(folds, desc="depth CNN folds", unit="fold", leave=False)):
        train = np.flatnonzero(~test)
        fold_settings = replace(settings, seed=settings.seed + fold)
        started = time.perf_counter()
        model = train_cnn([sequences[i] for i in train], index[train], len(classes), fold_settings)
        seconds.append(time.perf_counter() - started)
        counts.append(sum(len(v) for v in _views([sequences[i] for i in train],
                                                  settings.train_views_stride)))  # fmt: skip
        held = np.flatnonzero(test)
        pred = [vote(model, sequences[i], settings.test_views_stride) for i in held]
        truths.append(labels[held])
        preds.append(np.array([classes[p] for p in pred]))
    return DepthCnnRun(score_folds(classes, truths, preds), tuple(seconds), tuple(counts))
