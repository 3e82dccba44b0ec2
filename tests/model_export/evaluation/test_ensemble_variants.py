"""The ensemble variants, on two shards: each scored on every held-out group, the shipped seed
ensemble the rule's reference and the first row."""

from __future__ import annotations

from model_export.evaluation.ensemble_variants import SHIPPED, main, variants
from tests.model_export.evaluation.variant_study import check_variant_report


def test_every_variant_is_scored_on_the_held_out_groups(tmp_path):
    out = tmp_path / "ensemble_variants.json"
    report = main(["--shards", "2", "--out", str(out)])
    check_variant_report(report, list(variants()), SHIPPED, out)
