"""The family-diversity study: the fits it makes (sizes, families, no held-out row in a fit) and
its rows, on made-up features with a fast model; the command on two shards."""

from __future__ import annotations

import json

import numpy as np
from sklearn.linear_model import LogisticRegression

from model_export.evaluation.family_diversity import diversity_rows, fits, main


def _families() -> np.ndarray:
    return np.array(["a"] * 50 + ["b"] * 30 + ["c"] * 40)


def test_each_family_held_out_gets_fits_of_one_size_without_its_rows():
    family = _families()
    made = fits(family)
    assert [f["held_out"] for f in made] == ["a"] * 3 + ["b"] * 3 + ["c"] * 3
    for f in made:
        assert not np.isin(f["train"], f["test"]).any()
        assert set(family[f["test"]]) == {f["held_out"]}
        sizes = {len(g["train"]) for g in made if g["held_out"] == f["held_out"]}
        assert len(sizes) == 1  # every fit for one held-out family is the same size
    both = next(f for f in made if f["held_out"] == "a" and " + " in f["fitted_on"])
    assert len(both["train"]) == 30 and len(np.unique(both["train"])) == 30
    assert (family[both["train"]] == "b").sum() == 15 and (family[both["train"]] == "c").sum() == 15
    # Two families only: nothing to compare.
    assert fits(np.array(["a"] * 5 + ["b"] * 5)) == []


def test_rows_compare_both_families_with_one_alone():
    rng = np.random.default_rng(0)
    family = _families()
    labels = rng.integers(0, 2, len(family)).astype(str)
    x = rng.normal(size=(len(family), 3)) + labels.astype(int)[:, None]
    rows = diversity_rows(x, labels, family, lambda: LogisticRegression())
    assert [r["held_out"] for r in rows] == ["a", "b", "c"]
    for r in rows:
        assert len(r["alone"]) == 2 and 0.0 <= r["both"] <= 1.0
        assert abs(r["gain"] - (r["both"] - np.mean(list(r["alone"].values())))) < 1e-3
        assert abs(r["gain_over_better"] - (r["both"] - max(r["alone"].values()))) < 1e-3


def test_the_command_writes_its_report(tmp_path):
    out = tmp_path / "diversity.json"
    report = main(["--shards", "2", "--out", str(out)])
    assert json.loads(out.read_text()) == report
    assert out.with_suffix(".md").read_text().startswith("# More design families")
