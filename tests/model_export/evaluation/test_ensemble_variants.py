"""The ensemble variants, on two shards: each scored on every held-out group, the shipped seed
ensemble the rule's reference and the first row."""

from __future__ import annotations

import json

from model_export.evaluation.ensemble_variants import SHIPPED, main, variants


def test_every_variant_is_scored_on_the_held_out_groups(tmp_path):
    out = tmp_path / "ensemble_variants.json"
    report = main(["--shards", "2", "--out", str(out)])
    names = list(variants())
    assert names[0] == SHIPPED and len(names) == len(set(names))
    assert [r["variant"] for r in report["variants"]] == names
    assert report["rule"]["reference"] == SHIPPED and report["chosen"] in names
    groups = set(report["variants"][0]["held_out"])
    assert len(groups) >= 2
    for r in report["variants"]:
        assert set(r["held_out"]) == groups
        assert all(0.0 <= a <= 1.0 for a in r["held_out"].values())
    assert json.loads(out.read_text()) == report
    assert "Chosen:" in out.with_suffix(".md").read_text()
