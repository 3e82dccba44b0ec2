"""The sketched-family study: the fits it makes (sizes, no held-out row in a fit, the sketched
rows only where they belong), its verdict by the stated rule, and the command on two shards."""

from __future__ import annotations

import json

import numpy as np
from sklearn.linear_model import LogisticRegression

from model_export.evaluation.sketched_family import NEW, family_rows, fits, main, verdict


def _families() -> np.ndarray:
    return np.array(["a"] * 50 + ["b"] * 30 + ["c"] * 40 + [NEW] * 20)


def test_each_older_family_held_out_is_fitted_without_with_and_swapped():
    family = _families()
    made = fits(family)
    assert [(f["held_out"], f["fit"]) for f in made][:3] == [
        ("a", "without"), ("a", "with"), ("a", "swapped")]  # fmt: skip
    assert made[-1]["held_out"] == NEW and len(made) == 10
    for f in made:
        assert not np.isin(f["train"], f["test"]).any()
        assert set(family[f["test"]]) == {f["held_out"]}
        new_rows = (family[f["train"]] == NEW).sum()
        assert new_rows == {"without": 0, "with": 20, "swapped": 20, "older families": 0}[f["fit"]]
    a = {f["fit"]: f["train"] for f in made if f["held_out"] == "a"}
    assert len(a["without"]) == 70 and len(a["with"]) == 90 and len(a["swapped"]) == 70
    assert np.isin(a["swapped"], a["with"]).all() and len(np.unique(a["swapped"])) == 70


def test_the_verdict_follows_the_rule():
    def rows(gains):
        out = []
        for h, g in gains.items():
            out += [{"held_out": h, "fit": "without", "accuracy": 0.7},
                    {"held_out": h, "fit": "with", "accuracy": 0.7 + g},
                    {"held_out": h, "fit": "swapped", "accuracy": 0.7}]  # fmt: skip
        return out

    assert verdict(rows({"a": 0.01, "b": 0.01, "c": 0.0}))["adopt"]
    assert not verdict(rows({"a": 0.002, "b": 0.002, "c": 0.002}))["adopt"]  # too little
    assert not verdict(rows({"a": 0.04, "b": 0.04, "c": -0.02}))["adopt"]  # one family hurt
    assert verdict(rows({"a": 0.01, "b": 0.0, "c": 0.005}))["mean_gain_with"] == 0.005


def test_rows_score_every_fit_per_class():
    rng = np.random.default_rng(0)
    family = _families()
    labels = rng.integers(0, 2, len(family)).astype(str)
    x = rng.normal(size=(len(family), 3)) + labels.astype(int)[:, None]
    rows = family_rows(x, labels, family, lambda: LogisticRegression())
    assert len(rows) == 10
    for r in rows:
        assert 0.0 <= r["accuracy"] <= 1.0 and set(r["per_class"]) <= {"0", "1"}


def test_the_command_writes_its_report(tmp_path):
    out = tmp_path / "sketched.json"
    report = main(["--shards", "2", "--out", str(out)])
    assert json.loads(out.read_text()) == report
    assert out.with_suffix(".md").read_text().startswith("# The sketched family")
