"""The learning curve: nested shares of the training items, every group held out."""

from __future__ import annotations

import json

from model_export.evaluation import data_scaling
from tests.conftest import DEFAULT_BUNDLE, REPO


def test_the_curve_uses_nested_shares_and_never_trains_on_the_held_out_group(tmp_path):
    report = data_scaling.main(["--bundle", str(DEFAULT_BUNDLE), "--wide",
                                str(REPO / "data" / "wide_set"), "--cache", str(tmp_path / "c"),
                                "--reports", str(tmp_path / "r"), "--shards", "3",
                                "--fitted-below", "200"])  # fmt: skip
    written = json.loads((tmp_path / "r" / "data_scaling.json").read_text())
    assert written["held_out"] == report["held_out"]
    for name, by_share in report["held_out"].items():
        shares = {k: v for k, v in by_share.items() if k != "below 200"}
        counts = [v["configurations"] for v in shares.values()]
        assert counts == sorted(counts) and counts[-1] < 300, name
        assert all(0.0 <= v["accuracy"] <= 1.0 for v in by_share.values())
        # the first two shards' configurations, less the held-out group's
        assert 0 < by_share["below 200"]["configurations"] < counts[-1], name
    assert "int8" in report["features"] and "4 draw(s) turned" in report["features"]
    assert (tmp_path / "r" / "figures" / "data_scaling.png").stat().st_size > 0
