"""The fine-tuning measurement: the same encoder on both sides gives the same table, scored on
the held-out group only."""

from __future__ import annotations

import json

from model_export.evaluation.finetune_effect import main
from tests.conftest import REPO


def test_an_encoder_against_itself_differs_by_nothing_and_the_report_is_written(tmp_path):
    encoder = REPO / "bundles" / "paper" / "encoder.onnx"
    report = main(["--encoder", str(encoder), "--hold-out", "rig second", "--shards", "2",
                   "--cache", str(tmp_path / "cache"), "--reports", str(tmp_path)])  # fmt: skip
    assert report["encoders"]["frozen"] == report["encoders"]["fine-tuned"]
    assert 0 < report["held_out_captures"] < 200
    assert len(report["encoders"]["frozen"]) == 6
    assert all(0.0 <= r["accuracy"] <= 1.0 for r in report["encoders"]["frozen"])
    assert json.loads((tmp_path / "finetune.json").read_text())["held_out_group"] == "rig second"
    assert "| size + fpfh | 0.003 |" in (tmp_path / "finetune.md").read_text()
