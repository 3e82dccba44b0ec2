"""The third draw's study: the same held-out captures scored by a fit without and with it."""

from __future__ import annotations

import json

from model_export.datasets import wide_set
from model_export.evaluation import partial_turns
from model_export.evaluation.partial_turns import WITH, WITHOUT, adopt
from tests.conftest import DEFAULT_BUNDLE, REPO


def _means(whole: tuple[float, float], partial: tuple[float, float]) -> dict:
    return {WITHOUT: {"whole turns": whole[0], "partial turns": partial[0]},
            WITH: {"whole turns": whole[1], "partial turns": partial[1]}}  # fmt: skip


def test_the_rule_wants_partial_turns_up_and_whole_turns_kept():
    assert adopt(_means((0.74, 0.737), (0.60, 0.62)))
    assert not adopt(_means((0.74, 0.73), (0.60, 0.70)))  # whole turns lose a point
    assert not adopt(_means((0.74, 0.75), (0.60, 0.605)))  # partial turns barely move


def test_both_fits_are_scored_on_the_same_held_out_captures(tmp_path, monkeypatch):
    # The committed shards hold the first two draws only: the third starts early here, so
    # that 3 shards hold some of it (their clouds are whole turns; the study's plumbing is
    # what this checks).
    monkeypatch.setattr(wide_set, "DRAW2_START", 100)
    monkeypatch.setattr(wide_set, "DRAW3_START", 150)
    report = partial_turns.main(["--bundle", str(DEFAULT_BUNDLE), "--wide",
                                 str(REPO / "data" / "wide_set"), "--cache", str(tmp_path / "c"),
                                 "--shards", "3", "--out", str(tmp_path / "r.json")])  # fmt: skip
    written = json.loads((tmp_path / "r.json").read_text())
    assert written["held_out"] == report["held_out"]
    assert set(report["held_out"][WITHOUT]) == set(report["held_out"][WITH])
    assert any(n["partial turns"] > 0 for n in report["scored"].values())
    for name, n in report["scored"].items():
        assert n["whole turns"] > 0, name
        for fit in (WITHOUT, WITH):
            assert 0.0 <= report["held_out"][fit][name]["whole turns"] <= 1.0
    for fit in (WITHOUT, WITH):  # the means skip a group without partial turns
        assert 0.0 <= report["means"][fit]["partial turns"] <= 1.0
    assert " of the first two draws, " in report["training"]
    shipped = json.loads((DEFAULT_BUNDLE / "bundle.json").read_text())
    assert report["model"] == shipped["provenance"]["classifier"]["recipe"]["model"]  # no C
    assert "int8" in report["features"]
    assert (tmp_path / "r.md").read_text().count("| with the third draw |") == 2
