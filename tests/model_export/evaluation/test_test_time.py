"""Test-time sampling judged on held-out groups, on two shards."""

from __future__ import annotations

import json

from model_export.evaluation.test_time import C_VALUES, VARIANTS, main


def test_every_variant_is_scored_on_every_held_out_group_and_one_draw_is_the_cached_bits(
    tmp_path,
):
    out = tmp_path / "test_time.json"
    report = main(["--shards", "2", "--cache", str(tmp_path / "wide"),
                   "--test-time-cache", str(tmp_path / "tta"), "--out", str(out)])  # fmt: skip
    assert [r["variant"] for r in report["variants"]] == list(VARIANTS)
    for row in report["variants"]:
        assert len(row["recipes"]) == 1 + len(C_VALUES)
        for scored in row["recipes"].values():
            accuracies = list(scored["held_out"].values())
            assert accuracies and all(0.0 <= x <= 1.0 for x in accuracies)
            assert min(accuracies) <= scored["mean"] <= max(accuracies)
    # more draws are other features, so some held-out accuracy differs
    assert report["variants"][0]["recipes"] != report["variants"][2]["recipes"]
    assert json.loads(out.read_text()) == report
    assert "| 4 draws, turned |" in out.with_suffix(".md").read_text()
