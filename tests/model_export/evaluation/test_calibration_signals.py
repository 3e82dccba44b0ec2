"""The calibration-signal study on two shards: every calibration scored on every split, each
split's powers fitted without its own captures, and the rule's choice."""

from __future__ import annotations

import json

import numpy as np

from model_export.evaluation import calibration_signals as cs


def test_every_calibration_is_scored_on_every_split(tmp_path):
    out = tmp_path / "signals.json"
    report = cs.main(["--shards", "2", "--out", str(out), "--signals-cache", str(tmp_path / "s")])
    splits = set(report["splits"])
    assert len([s for s in splits if s.startswith("items")]) == 5 and len(splits) >= 7
    assert list(report["calibrations"]) == list(cs.CALIBRATIONS)
    for row in report["calibrations"].values():
        assert set(row["ece"]) == splits and all(0.0 <= e <= 1.0 for e in row["ece"].values())
    assert report["chosen"] in cs.CALIBRATIONS and json.loads(out.read_text()) == report
    assert "**Chosen:" in out.with_suffix(".md").read_text()
    # A second run reads every split from the cache and gives the same figures.
    again = cs.main(["--shards", "2", "--out", str(out), "--signals-cache", str(tmp_path / "s")])
    assert again["calibrations"] == report["calibrations"]


def _part(test, rng):
    n = len(test)
    return {"test": np.asarray(test), "logits": rng.normal(size=(n, 5)),
            "truth": rng.integers(0, 5, n), "distance": rng.random(n) + 0.5,
            "neighbours": rng.random(n) + 0.5, "spread": rng.random(n) * 0.1}  # fmt: skip


def test_a_split_is_never_calibrated_on_its_own_captures():
    rng = np.random.default_rng(0)
    parts = {"a": _part([0, 1, 2, 3], rng), "b": _part([4, 5, 6, 7], rng),
             "items 0": _part([0, 4, 8], rng), "items 1": _part([1, 5, 9], rng)}  # fmt: skip
    pool = cs.pooled(parts, "a")
    # b whole, and only the item folds' captures 8 and 9 (0, 1 are a's own).
    assert len(pool["truth"]) == 4 + 2 + 2
    assert np.array_equal(pool["distance"][4:6], parts["items 0"]["distance"][1:])


def test_the_rule_needs_a_clear_gain_and_no_split_much_worse():
    shipped = {"ece": {"x": 0.10, "y": 0.10}, "mean": 0.10}
    rows = {cs.SHIPPED: shipped,
            "small gain": {"ece": {"x": 0.095, "y": 0.095}, "mean": 0.095},
            "one split worse": {"ece": {"x": 0.02, "y": 0.12}, "mean": 0.07}}  # fmt: skip
    assert cs.adopt(rows) == cs.SHIPPED
    rows["clear"] = {"ece": {"x": 0.08, "y": 0.085}, "mean": 0.0825}
    assert cs.adopt(rows) == "clear"
