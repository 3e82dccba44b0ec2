"""The recipe variants, on two shards: every variant is scored on every group present."""

from __future__ import annotations

import json

from model_export.evaluation.recipe_variants import ENSEMBLE_C, LARGER_C, main


def test_every_variant_is_scored_on_the_held_out_groups(tmp_path):
    out = tmp_path / "variants.json"
    report = main(["--shards", "2", "--out", str(out)])
    assert len(report["variants"]) == len(LARGER_C) + len(ENSEMBLE_C)
    for v in report["variants"]:
        assert v["held_out"] and all(0.0 <= a <= 1.0 for a in v["held_out"].values())
        assert min(v["held_out"].values()) <= v["mean"] <= max(v["held_out"].values())
    assert json.loads(out.read_text()) == report
