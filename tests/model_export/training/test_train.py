"""Claims about resuming pretraining on a corpus with more classes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from model_export.training.network import KnnNet, NetworkConfig
from model_export.training.train import TrainConfig, train, widen_head


def _corpus(path, class_names, per_class=12, seed=0):
    rng = np.random.default_rng(seed)
    labels = np.repeat(np.arange(len(class_names)), per_class)
    # each class a differently stretched blob, so there is something to learn
    scale = 0.3 + 0.5 * rng.random((len(class_names), 3))
    points = rng.normal(size=(len(labels), 2048, 3)) * scale[labels][:, None, :]
    is_val = np.zeros(len(labels), dtype=bool)
    is_val[::per_class] = True
    np.savez(path, points=points.astype(np.float16), labels=labels,
             class_names=np.array(class_names), is_val=is_val)  # fmt: skip
    return path


def test_widening_copies_every_weight_and_moment_and_adds_rows_for_the_new_classes():
    torch.manual_seed(0)
    old = KnnNet(NetworkConfig(n_classes=3))
    old_opt = torch.optim.Adam(old.parameters())
    old.train()
    pts = torch.randn(4, 64, 3)
    knn = torch.randint(0, 64, (4, 64, 8))
    old(pts, knn).sum().backward()
    old_opt.step()
    new = KnnNet(NetworkConfig(n_classes=5))
    new_opt = torch.optim.Adam(new.parameters())
    widen_head(new, new_opt, old.state_dict(), old_opt.state_dict())
    for key, value in old.state_dict().items():
        widened = new.state_dict()[key]
        np.testing.assert_array_equal(widened[: len(value)] if value.dim() else widened, value)
    last_w = new.head.layers[-2].weight
    assert last_w.shape[0] == 5
    moments = new_opt.state[last_w]["exp_avg"]
    np.testing.assert_array_equal(moments[:3], old_opt.state[old.head.layers[-2].weight]["exp_avg"])
    assert not moments[3:].any()
    with pytest.raises(ValueError, match="cannot widen"):
        widen_head(KnnNet(NetworkConfig(n_classes=2)), new_opt, old.state_dict(),
                   old_opt.state_dict())  # fmt: skip


def test_a_run_resumes_on_a_corpus_with_classes_added_after_its_own_and_records_it(tmp_path):
    cfg = TrainConfig(epochs=1, batch_size=8, n_points=128, checkpoint_every_batches=2)
    small = _corpus(tmp_path / "small.npz", ["a", "b", "c"])
    wide = _corpus(tmp_path / "wide.npz", ["a", "b", "c", "d"])
    other = _corpus(tmp_path / "other.npz", ["b", "a", "c", "d"])
    run = tmp_path / "run"
    first = train(small, run, cfg)
    seen = first["samples_seen"]
    assert seen > 0 and "widened" not in first
    state = train(wide, run, TrainConfig(**{**cfg.__dict__, "epochs": 2}))
    assert state["widened"] == [{"samples_seen": seen, "classes_before": 3, "classes_after": 4,
                                 "added": ["d"]}]  # fmt: skip
    assert state["samples_seen"] > seen and state["epoch"] == 2
    ckpt = torch.load(run / "checkpoint.pt", weights_only=False)
    assert ckpt["class_names"] == ["a", "b", "c", "d"]
    assert ckpt["model"]["head.layers.6.weight"].shape[0] == 4
    with pytest.raises(ValueError, match="other classes"):
        train(other, run, TrainConfig(**{**cfg.__dict__, "epochs": 3}))
