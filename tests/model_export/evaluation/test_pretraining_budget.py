"""More pretraining judged on held-out families, on two shards: the shipped encoder and a
checkpoint exported and scored alike."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from model_export.evaluation.pretraining_budget import RECIPES, main

CHECKPOINT = Path("checkpoints/garments_only.pt")


def _tiny_corpus(path: Path, class_names: list[str]) -> Path:
    """A stand-in for the shape corpus (built, not committed) of the checkpoint's classes:
    random shapes, a few of them validation, enough for its validation accuracy."""
    rng = np.random.default_rng(0)
    np.savez(path, points=rng.normal(size=(12, 2048, 3)).astype(np.float32),
             labels=np.arange(12) % len(class_names), is_val=np.arange(12) >= 6,
             class_names=np.array(class_names))  # fmt: skip
    return path


def test_the_shipped_encoder_and_a_checkpoint_are_scored_on_every_held_out_group(tmp_path):
    out = tmp_path / "budget.json"
    state = torch.load(CHECKPOINT, weights_only=False, map_location="cpu")
    names = [str(c) for c in state["class_names"]]
    # Each checkpoint is scored on the corpus of its own classes, whichever comes first.
    other_classes = _tiny_corpus(tmp_path / "other.npz", [*names, "extra"])
    corpus = _tiny_corpus(tmp_path / "corpus.npz", names)
    report = main(["--checkpoint", str(CHECKPOINT), "--shards", "2", "--cache", str(tmp_path),
                   "--corpus", str(other_classes), "--corpus", str(corpus),
                   "--work", str(tmp_path / "work"), "--out", str(out)])  # fmt: skip
    shipped, other = report["encoders"]
    assert shipped["samples_seen"] == 100_608
    assert other["samples_seen"] == state["state"]["samples_seen"]
    assert 0.0 <= other["val_accuracy"] <= 1.0
    assert other["corpus"] == str(corpus) and other["classes"] == len(names)
    assert (tmp_path / "work" / "encoder-0" / "encoder.onnx").exists()
    for row in report["encoders"]:
        assert set(row["recipes"]) == set(RECIPES)
        for scored in row["recipes"].values():
            accuracies = list(scored["held_out"].values())
            assert accuracies and all(0.0 <= x <= 1.0 for x in accuracies)
            assert min(accuracies) <= scored["mean"] <= max(accuracies)
    # Two different networks: their features, and so some held-out accuracy, differ.
    assert shipped["recipes"] != other["recipes"]
    assert json.loads(out.read_text()) == report
    assert "| 100,608 |" in out.with_suffix(".md").read_text()
