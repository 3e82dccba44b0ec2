"""The MLP variants, on two shards: each scored on the held-out groups, the ensemble's members
one by one, and the shipped MLP the rule's reference."""

from __future__ import annotations

import json

from model_export.evaluation.mlp_variants import ENSEMBLE, SHIPPED, main, variants


def test_every_variant_and_every_seed_is_scored_on_the_held_out_groups(tmp_path):
    out = tmp_path / "mlp_variants.json"
    report = main(["--shards", "2", "--out", str(out)])
    names = list(variants())
    assert names[0] == SHIPPED and ENSEMBLE in names
    assert [r["variant"] for r in report["variants"]] == names
    assert report["rule"]["reference"] == SHIPPED and report["chosen"] in names
    groups = report["variants"][0]["held_out"]
    seeds = report["single_seeds"]
    assert set(seeds["per_seed"]) == set(groups)
    shipped = next(r for r in report["variants"] if r["variant"] == SHIPPED)
    for g, per_seed in seeds["per_seed"].items():
        assert len(per_seed) == 5 and all(0.0 <= a <= 1.0 for a in per_seed)
        # Seed 0's member is the shipped MLP fitted on the same rows.
        assert per_seed[0] == shipped["held_out"][g]
        assert seeds["held_out"][g]["min"] <= seeds["held_out"][g]["max"]
    assert json.loads(out.read_text()) == report
    assert "single seeds" in out.with_suffix(".md").read_text()
