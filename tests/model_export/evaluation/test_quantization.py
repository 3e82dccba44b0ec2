"""The int8-on-the-replicas comparison: its paired test and its rule."""

import math

import numpy as np
import pytest

from model_export.evaluation.quantization import compare, mcnemar_p, paired, unchanged
from model_export.garments.hanging import GARMENT_CLASSES


def test_mcnemar_p_is_one_without_discordance_and_small_for_a_lopsided_split():
    assert mcnemar_p(0, 0) == 1.0
    assert mcnemar_p(3, 3) == 1.0
    # 10 to 0: twice the chance of 10 heads in 10 fair tosses.
    assert mcnemar_p(10, 0) == pytest.approx(2 / 2**10)
    assert mcnemar_p(0, 10) == mcnemar_p(10, 0)
    # 7 to 2 of 9: the two-sided binomial tail.
    tail = sum(math.comb(9, i) for i in range(3)) / 2**9
    assert mcnemar_p(7, 2) == pytest.approx(2 * tail)


def test_paired_counts_the_captures_each_side_alone_gets_right():
    truth = np.array(["a", "a", "b", "b", "c"])
    first = np.array(["a", "b", "b", "a", "c"])  # right: 0, 2, 4
    second = np.array(["a", "a", "a", "b", "c"])  # right: 0, 1, 3, 4
    r = paired(truth, first, second)
    assert r["accuracy"] == [0.6, 0.8]
    assert (r["right_first_only"], r["right_second_only"]) == (1, 2)
    assert r["difference"] == pytest.approx(0.2)
    assert r["mcnemar_p"] == pytest.approx(mcnemar_p(1, 2))


def _replica_like(n_items: int = 3, per_item: int = 4, seed: int = 0):
    rng = np.random.default_rng(seed)
    labels, items, datasets, rows = [], [], [], []
    for k, c in enumerate(GARMENT_CLASSES):
        for i in range(n_items):
            for dataset in ("random_grasp", "lowest_point", "unfolding_point"):
                for _ in range(per_item):
                    labels.append(c)
                    items.append(f"{c}-{i}")
                    datasets.append(dataset)
                    rows.append(rng.normal(size=6) + 3.0 * np.eye(6)[k])
    return np.array(rows), np.array(labels), np.array(items), np.array(datasets)


RECIPE = {"descriptors": [], "model": "logreg", "C": 1.0}


def test_the_same_features_twice_are_unchanged_and_noise_drowning_the_signal_is_not():
    x, labels, items, datasets = _replica_like()
    same = compare(x, x.copy(), labels, items, datasets, RECIPE)
    assert set(same) == {"random_grasp", "lowest_point", "mixed"}
    for r in same.values():
        assert r["right_first_only"] == r["right_second_only"] == 0
        assert r["mcnemar_p"] == 1.0
        assert r["accuracy"][0] == r["accuracy"][1] > 0.9
    assert same["mixed"]["captures"] == 2 * same["lowest_point"]["captures"]
    assert unchanged(same)
    noisy = x + np.random.default_rng(1).normal(scale=30.0, size=x.shape)
    worse = compare(x, noisy, labels, items, datasets, RECIPE)
    assert not unchanged(worse)
    assert all(r["difference"] < 0 for r in worse.values())
