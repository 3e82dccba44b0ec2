"""The classifier variants, on two shards, and the rule that picks among them."""

from __future__ import annotations

import json

from model_export.evaluation.model_variants import SHIPPED, adopt, main, variants


def _row(name: str, *accuracies: float) -> dict:
    held = {f"g{i}": a for i, a in enumerate(accuracies)}
    return {"variant": name, "held_out": held, "mean": sum(accuracies) / len(accuracies)}


def test_the_rule_keeps_the_shipped_model_unless_another_gains_everywhere():
    shipped = _row(SHIPPED, 0.70, 0.60)
    assert adopt([shipped, _row("close", 0.705, 0.605)]) == SHIPPED  # gains too little
    assert adopt([shipped, _row("uneven", 0.80, 0.58)]) == SHIPPED  # loses 2 points on g1
    assert adopt([shipped, _row("better", 0.72, 0.62), _row("best", 0.74, 0.61)]) == "best"


def test_every_variant_is_scored_on_the_held_out_groups(tmp_path):
    out = tmp_path / "variants.json"
    report = main(["--shards", "2", "--out", str(out)])
    assert [r["variant"] for r in report["variants"]] == list(variants())
    for v in report["variants"]:
        assert v["held_out"] and all(0.0 <= a <= 1.0 for a in v["held_out"].values())
        assert min(v["held_out"].values()) <= v["mean"] <= max(v["held_out"].values())
    assert report["chosen"] in variants()
    assert json.loads(out.read_text()) == report
    assert out.with_suffix(".md").read_text().count("\n| ") == len(report["variants"]) + 1
