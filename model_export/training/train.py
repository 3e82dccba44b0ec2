"""Pretrain the k-NN network on the shape corpus, as in the paper (Sec. III-C), resumably.

    python -m model_export.training.train --corpus data/corpus/corpus.npz --out runs/pretrain \
        --epochs 100 --max-minutes 40

Each epoch draws a fresh random 1024 of the 2048 points per shape and a random rotation about
the vertical axis; sampling, normalisation and k-NN are the service's own functions.

A run resumed on a corpus that has the checkpoint's classes and more after them (the widened
corpus, ``model_export.corpus.build --cloth-like``) goes on with the head widened: the old
classes keep their output rows and the optimiser its moments, the new rows start from the
network's initialisation (`widen_head`), and the interrupted epoch starts again on the new corpus.
The checkpoint's ``state["widened"]`` says when that happened.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from model_export.training.network import KnnNet, NetworkConfig
from service.pipeline.flow import Preprocessing
from service.pipeline.neighbours import knn_batch
from service.pipeline.sampling import sample_cloud


@dataclass(frozen=True)
class TrainConfig:
    """The paper's optimiser settings; the budget is ours (CPU)."""

    epochs: int = 100
    batch_size: int = 32
    lr: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.999)
    n_points: int = Preprocessing.n_points
    k: int = Preprocessing.k
    seed: int = 0
    threads: int = 2
    max_minutes: float = 40.0
    checkpoint_every_batches: int = 50


def rotate_about_z(points: np.ndarray, angle_rad: float) -> np.ndarray:
    """(n, 3) rotated by `angle_rad` about the vertical (z) axis."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)
    return points @ R.T


def make_batch(
    clouds: np.ndarray, rng: np.random.Generator, n_points: int, k: int, augment: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample, normalise (service code), rotate, and find neighbours for a batch of shapes."""
    pts = []
    for cloud in clouds:
        p = sample_cloud(cloud.astype(np.float32), n_points, rng)
        if augment:
            p = rotate_about_z(p, rng.uniform(0.0, 2 * np.pi))
        pts.append(p)
    batch = np.stack(pts).astype(np.float32)
    return torch.from_numpy(batch), torch.from_numpy(knn_batch(batch, k))


def evaluate(
    net: KnnNet, clouds: np.ndarray, labels: np.ndarray, n_classes: int, cfg: TrainConfig
) -> tuple[float, list[float]]:
    """Overall and per-class accuracy with a fixed sampling (seed 12345)."""
    net.eval()
    rng = np.random.default_rng(12345)
    preds = []
    with torch.no_grad():
        for i in range(0, len(clouds), 64):
            pts, knn = make_batch(clouds[i : i + 64], rng, cfg.n_points, cfg.k, augment=False)
            preds.append(net(pts, knn).argmax(1).numpy())
    pred = np.concatenate(preds) if preds else np.zeros(0, dtype=np.int64)
    per_class = [
        float((pred[labels == c] == c).mean()) if np.any(labels == c) else float("nan")
        for c in range(n_classes)
    ]
    return float((pred == labels).mean()), per_class


def widen_head(
    net: KnnNet, opt: torch.optim.Optimizer, old_model: dict[str, Any], old_optimizer: dict
) -> None:
    """Load a checkpoint whose last layer has fewer output rows (classes) than `net`'s.

    Every tensor of the same shape is copied; the last layer's first rows are the old ones, the
    rest keep `net`'s initialisation. The optimiser's moments are copied likewise, zero for the
    new rows (as for a parameter never stepped).
    """
    fresh = net.state_dict()
    for key, old in old_model.items():
        new = fresh[key]
        if new.shape == old.shape:
            fresh[key] = old
        elif new.shape[1:] == old.shape[1:] and new.shape[0] > old.shape[0]:
            fresh[key] = torch.cat([old, new[old.shape[0] :]])
        else:
            raise ValueError(f"{key}: cannot widen {tuple(old.shape)} to {tuple(new.shape)}")
    net.load_state_dict(fresh)
    params = list(net.parameters())
    moments: dict[int, dict[str, Any]] = {}
    for index, entry in old_optimizer["state"].items():
        shape = params[int(index)].shape
        moments[int(index)] = {}
        for name, value in entry.items():
            if torch.is_tensor(value) and value.dim() > 0 and value.shape != shape:
                pad = torch.zeros((shape[0] - value.shape[0], *value.shape[1:]), dtype=value.dtype)
                value = torch.cat([value, pad])
            moments[int(index)][name] = value
    opt.load_state_dict({"state": moments, "param_groups": old_optimizer["param_groups"]})


def train(corpus_path: Path, out: Path, cfg: TrainConfig) -> dict:
    """Run or resume training until `cfg.epochs` or `cfg.max_minutes`; return the history."""
    torch.set_num_threads(cfg.threads)
    data = np.load(corpus_path, allow_pickle=False)
    points, labels, is_val = data["points"], data["labels"].astype(np.int64), data["is_val"]
    class_names = [str(c) for c in data["class_names"]]
    n_classes = len(class_names)
    tr_x, tr_y = points[~is_val], labels[~is_val]
    va_x, va_y = points[is_val], labels[is_val]
    torch.manual_seed(cfg.seed)
    net = KnnNet(NetworkConfig(k=cfg.k, n_classes=n_classes))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, betas=cfg.betas)
    loss_fn = nn.NLLLoss()
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "checkpoint.pt"
    state: dict[str, Any] = {
        "epoch": 0,
        "batch": 0,
        "samples_seen": 0,
        "seconds": 0.0,
        "history": [],
    }
    rng_state = None
    if ckpt_path.exists():
        ckpt = torch.load(ckpt_path, weights_only=False)
        old_names = [str(c) for c in ckpt.get("class_names", class_names)]
        state = ckpt["state"]
        if old_names == class_names:
            net.load_state_dict(ckpt["model"])
            opt.load_state_dict(ckpt["optimizer"])
            rng_state = ckpt["rng"]
            print(f"resumed at epoch {state['epoch']} batch {state['batch']}")
        elif class_names[: len(old_names)] == old_names:
            widen_head(net, opt, ckpt["model"], ckpt["optimizer"])
            state["widened"] = state.get("widened", []) + [{
                "samples_seen": state["samples_seen"], "classes_before": len(old_names),
                "classes_after": n_classes, "added": class_names[len(old_names):]}]  # fmt: skip
            state["batch"] = 0
            print(f"resumed at epoch {state['epoch']} with the head widened from "
                  f"{len(old_names)} to {n_classes} classes")  # fmt: skip
        else:
            raise ValueError(
                f"{ckpt_path} was trained on other classes than {corpus_path}'s "
                "(a run resumes only on a corpus that adds classes after the checkpoint's)"
            )

    def save(rng: np.random.Generator) -> None:
        tmp = ckpt_path.with_suffix(".tmp")
        torch.save(
            {
                "model": net.state_dict(),
                "optimizer": opt.state_dict(),
                "state": state,
                "rng": rng.bit_generator.state,
                "config": asdict(cfg),
                "class_names": class_names,
            },
            tmp,
        )
        tmp.replace(ckpt_path)

    started = time.time()
    seconds_before = state["seconds"]
    deadline = started + cfg.max_minutes * 60
    stopped_early = False
    while state["epoch"] < cfg.epochs and not stopped_early:
        epoch_rng = np.random.default_rng([cfg.seed, state["epoch"]])
        order = epoch_rng.permutation(len(tr_x))
        rng = np.random.default_rng([cfg.seed, state["epoch"], 1])
        if rng_state is not None:
            rng.bit_generator.state = rng_state
            rng_state = None
        n_batches = len(order) // cfg.batch_size
        net.train()
        bar = tqdm(
            range(state["batch"], n_batches),
            desc=f"epoch {state['epoch'] + 1}",
            initial=state["batch"],
            total=n_batches,
            mininterval=5,
        )
        losses = []
        for b in bar:
            idx = order[b * cfg.batch_size : (b + 1) * cfg.batch_size]
            pts, knn = make_batch(tr_x[idx], rng, cfg.n_points, cfg.k, augment=True)
            opt.zero_grad()
            loss = loss_fn(net(pts, knn), torch.from_numpy(tr_y[idx]))
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            state["batch"] = b + 1
            state["samples_seen"] += len(idx)
            state["seconds"] = seconds_before + time.time() - started
            bar.set_postfix(loss=f"{np.mean(losses[-20:]):.3f}")
            if (b + 1) % cfg.checkpoint_every_batches == 0:
                save(rng)
            if time.time() > deadline:
                stopped_early = True
                break
        if stopped_early and state["batch"] < n_batches:
            save(rng)
            break
        val_acc, per_class = evaluate(net, va_x, va_y, n_classes, cfg)
        state["history"].append(
            {
                "epoch": state["epoch"] + 1,
                "train_loss": float(np.mean(losses)) if losses else None,
                "val_accuracy": val_acc,
                "per_class": per_class,
                "samples_seen": state["samples_seen"],
                "seconds": state["seconds"],
            }
        )
        print(f"epoch {state['epoch'] + 1}: val accuracy {val_acc:.3f}")
        state["epoch"] += 1
        state["batch"] = 0
        save(rng)
        torch.save(
            {
                "encoder": net.encoder.state_dict(),
                "class_names": class_names,
                "state": state,
                "config": asdict(cfg),
            },
            out / "encoder.pt",
        )
    (out / "history.json").write_text(
        json.dumps({"class_names": class_names, "state": state, "config": asdict(cfg)}, indent=1)
    )
    return state


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--corpus", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--max-minutes", type=float, default=40.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cfg = TrainConfig(
        epochs=args.epochs, max_minutes=args.max_minutes, threads=args.threads, seed=args.seed
    )
    train(args.corpus, args.out, cfg)


if __name__ == "__main__":
    main()
