"""Candidates scored side by side on the benchmark's test sources: every source and class, the
same numbers for the same bundle, and no bundle of another encoder or preprocessing."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from model_export.evaluation.candidates import markdown, score
from model_export.evaluation.sources import Entry, Sizes, cases
from service.bundle import load_bundle

REPO = Path(__file__).resolve().parents[3]


def _entries() -> list[Entry]:
    rng = np.random.default_rng(0)
    picked = [c for c in cases(Sizes(foreign_seeds=1)) if c.source in ("train", "in_distribution",
              "foreign_meshes")][::7]  # fmt: skip
    cloud = lambda: (rng.random((3000, 3)) * [0.4, 0.1, -0.8]).astype(np.float32)  # noqa: E731
    return [Entry(c, cloud(), np.zeros((1, 64, 64), np.float16), "x") for c in picked]


def test_each_candidate_is_scored_on_every_test_source_and_never_on_train():
    default = load_bundle(REPO / "bundles" / "default", threads=1)
    entries = _entries()
    scores = score({"a": default, "b": default}, entries)
    sources = {e.case.source for e in entries} - {"train"}
    assert set(scores["a"]) == sources and scores["a"] == scores["b"]
    for s, v in scores["a"].items():
        assert v["captures"] == sum(e.case.source == s for e in entries)
        assert 0.0 <= v["overall"] <= 1.0 and 0.2 <= v["mean_top"] <= 1.0
    report = {"command": "x", "seconds": 1.0, "scores": scores,
              "bundles": {n: {"folder": n, "what": "w"} for n in scores}}  # fmt: skip
    assert markdown(report).count("\n| a |") == 1 + len(sources)


def test_bundles_of_another_preprocessing_are_refused():
    default = load_bundle(REPO / "bundles" / "default", threads=1)
    other = replace(default, preprocessing=replace(default.preprocessing, test_time_samples=1))
    with pytest.raises(ValueError, match="does not share"):
        score({"a": default, "b": other}, _entries())
