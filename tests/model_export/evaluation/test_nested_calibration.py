"""The nested calibration loop on two shards: every group scored, and a stopped run resumed from
its checkpoint without fitting again."""

from __future__ import annotations

import json

import pytest

from model_export.bundles import wide
from model_export.evaluation.nested_calibration import main


def test_each_group_is_scored_and_a_second_run_resumes_without_fitting(tmp_path, monkeypatch):
    out, checkpoint = tmp_path / "nested.json", tmp_path / "checkpoint.json"
    args = ["--shards", "2", "--kinds", "none", "--out", str(out), "--checkpoint", str(checkpoint)]
    report = main(args)
    groups = set(report["groups"])
    assert len(groups) >= 2 and set(report["held_out"]["none"]) == groups
    assert all(0.0 <= r["ece"] <= 1.0 for r in report["held_out"]["none"].values())
    assert report["chosen"] == "none" and json.loads(out.read_text()) == report
    assert "Chosen by the lowest mean ECE: **none**" in out.with_suffix(".md").read_text()

    def refit(*_args, **_kwargs):
        raise AssertionError("a scored group was fitted again")

    monkeypatch.setattr(wide, "fit_recipe", refit)
    again = main(args)
    assert again["held_out"] == report["held_out"] and again["mean_ece"] == report["mean_ece"]
    # A kind not yet scored does fit: the checkpoint holds only what was scored.
    with pytest.raises(AssertionError, match="fitted again"):
        main([*args[:3], "novelty", *args[4:]])
