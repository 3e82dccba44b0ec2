"""The capture-fault study: its captures are the benchmark's, its stopping rule is chosen on
the product's own designs only, and the rule's figures count what a session would do."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from model_export.datasets.foreign import FOREIGN_ROOT
from model_export.datasets.garment_set import GarmentConfig
from model_export.evaluation import capture_faults as cf
from model_export.evaluation.sources import ITEM_SEED_BASE, Case, Sizes, make_capture
from service.pipeline.classifier import GarmentClassifier
from service.pipeline.session import StoppingRule


def _row(source: str, label: str, views: list[tuple[int, str, float, float]]) -> dict:
    steps = [{"views": k, "label": y, "top": p, "turn_deg": t} for k, y, p, t in views]
    return {"source": source, "label": label, "conditions": {}, "views": steps}


def test_the_stopping_rule_refuses_foreign_rows():
    own = [_row("in_distribution", "pants", [(3, "pants", 0.9, 20.0), (36, "pants", 0.9, 350.0)])]
    cf.choose_rule(own)
    with pytest.raises(ValueError, match="own|only"):
        cf.choose_rule(own + [_row("foreign_meshes", "pants", [(36, "pants", 0.9, 350.0)])])


def test_the_rule_stops_at_the_first_settled_view_and_counts_its_views():
    rows = [
        _row("in_distribution", "pants", [(3, "towel", 0.95, 20), (9, "pants", 0.9, 80),
                                          (36, "pants", 0.5, 350)]),
        _row("rest_shapes", "shirt", [(3, "shirt", 0.6, 20), (9, "towel", 0.7, 80),
                                      (36, "shirt", 0.8, 350)]),
    ]  # fmt: skip
    f = cf.rule_figures(rows, StoppingRule(min_turn_deg=60, min_top_probability=0.85))
    # the first stops at 9 views (right), the second never settles: all 36 views (right)
    assert f == {"accuracy_at_stop": 1.0, "mean_views": 22.5, "accuracy_all_views": 1.0,
                 "same_label_as_all_views": 1.0, "captures": 2}  # fmt: skip
    rule, figures = cf.choose_rule(rows)
    assert figures["accuracy_at_stop"] >= figures["accuracy_all_views"] - cf.RULE_TOLERANCE
    assert figures["mean_views"] <= 22.5 and rule.chosen_on


def test_the_cloud_errors_are_zero_on_the_mesh_itself():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    samples = cf.surface_samples(v, faces, 5000, np.random.default_rng(0))
    assert samples[:, 2].max() == 0 and samples[:, :2].min() >= 0 and samples[:, :2].max() <= 1
    assert cf.cloud_errors_mm(samples, samples)["chamfer_mm"] == 0.0
    shifted = cf.cloud_errors_mm(samples + [0, 0, 0.01], samples)
    assert shifted["accuracy_mm"] == pytest.approx(10.0, abs=0.1)


@pytest.mark.slow
def test_the_study_renders_the_benchmarks_own_capture():
    # the benchmark's first in-distribution case, made here so that no foreign mesh is read
    garment = GarmentConfig("pants", ITEM_SEED_BASE["in_distribution"], "random", config_seed=0)
    case = Case("in_distribution", garment, "product", 36, ITEM_SEED_BASE["in_distribution"] * 10)
    if FOREIGN_ROOT.exists():  # the case list also names the foreign meshes
        assert case in cf.study_cases(Sizes())
    _, _, capture, rig = cf.nominal_capture(case)
    reference, _ = make_capture(case, None)
    assert rig is not None and np.array_equal(capture.depth_m, reference.depth_m)
    assert np.array_equal(capture.T_world_gripper, reference.T_world_gripper)


class _Always:
    """An estimator that answers one class with probability 0.9, whatever it is shown."""

    classes_ = np.array(["pants", "shorts", "shirt", "tshirt", "towel"])

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        return np.tile([0.025, 0.025, 0.025, 0.025, 0.9], (len(x), 1))


@pytest.fixture(scope="module")
def views_case():
    """A case of a views-only source (nominal and views so far: 13 fusions), run once."""
    garment = GarmentConfig("tshirt", ITEM_SEED_BASE["second_rig"], "random", config_seed=0)
    case = Case("second_rig", garment, "second", 18, ITEM_SEED_BASE["second_rig"] * 10)
    row, features = cf.run_case(case)
    return case, row, features


def test_rows_scored_again_from_their_features_are_the_rows(views_case):
    _, row, features = views_case
    answered = [f"views {s['views']}" for s in row["views"] if s["label"] is not None]
    assert answered and set(features) == {"nominal", *answered}
    assert cf.rescore(row, features, cf._bundle()) == row


def test_a_refitted_classifier_rescores_every_condition_and_view_and_nothing_else(views_case):
    _, row, features = views_case
    other = SimpleNamespace(classifier=GarmentClassifier(_Always(), tuple(_Always.classes_)))
    again = cf.rescore(row, features, other)  # type: ignore[arg-type]
    for name, cell in again["conditions"].items():
        assert (cell["label"], cell["top"]) == ("towel", 0.9)
        errors = {k: v for k, v in cell.items() if k not in ("label", "top")}
        assert errors == {k: v for k, v in row["conditions"][name].items()
                          if k not in ("label", "top")}  # fmt: skip
    for step, was in zip(again["views"], row["views"], strict=True):
        if was["label"] is not None:
            assert (step["label"], step["top"]) == ("towel", 0.9)
        assert (step["views"], step.get("turn_deg")) == (was["views"], was.get("turn_deg"))
    assert again["classifier"] == cf.classifier_digest()


def test_collect_scores_cached_rows_of_another_classifier_again(views_case, tmp_path):
    case, row, features = views_case
    folder = tmp_path / cf.cache_tag()
    stale = {**row, "classifier": "an earlier fit",
             "conditions": {k: {**v, "label": "pants", "top": 0.0}
                            for k, v in row["conditions"].items()}}  # fmt: skip
    cf.write_features(folder, case.key, features)
    (folder / f"{case.key}.json").write_text(json.dumps(stale))
    (rescored,) = cf.collect([case], tmp_path, workers=1)
    assert rescored == row
    assert json.loads((folder / f"{case.key}.json").read_text()) == row


def _paired_row(source: str, item: str, before: bool, after: bool) -> dict:
    condition = cf.PAIRED_CONDITIONS[1] + " refined"
    return {"source": source, "item": item, "label": "shirt",
            "conditions": {"nominal": {"label": "shirt" if before else "pants"},
                           condition: {"label": "shirt" if after else "towel"}}}  # fmt: skip


def test_the_paired_change_counts_each_capture_against_itself():
    rows = [_paired_row("a", f"g{i}", True, True) for i in range(6)]
    rows += [_paired_row("a", "g6", True, False), _paired_row("a", "g7", False, True)]
    rows += [_paired_row("a", "g8", True, False), _paired_row("b", "g0", False, False)]
    p = cf.paired_change(rows, cf.PAIRED_CONDITIONS[1] + " refined")
    assert p is not None
    assert (p["lost"], p["gained"], p["captures"]) == (2, 1, 10)
    assert p["garments"] == 10  # source/item: "b/g0" is not "a/g0"
    assert np.isclose(p["difference"], -0.1)
    low, high = p["interval90"]
    assert low <= p["difference"] <= high and low < high


def test_the_paired_interval_draws_a_garments_captures_together():
    # One garment's four captures are all lost: resampled together, the interval is wider than
    # the same four losses spread over four garments.
    together = [_paired_row("a", "g0", True, False) for _ in range(4)]
    together += [_paired_row("a", f"g{i}", True, True) for i in range(1, 9) for _ in range(4)]
    spread = [_paired_row("a", f"g{i}", True, i > 3) for i in range(36)]
    name = cf.PAIRED_CONDITIONS[1] + " refined"
    a, b = cf.paired_change(together, name), cf.paired_change(spread, name)
    assert a is not None and b is not None
    assert np.isclose(a["difference"], b["difference"])
    assert np.ptp(a["interval90"]) > np.ptp(b["interval90"])
    assert cf.paired_change(together, "no such condition") is None


def test_the_summary_holds_the_paired_losses_per_source_and_pooled():
    rows = [_paired_row("in_distribution", f"g{i}", True, i % 3 > 0) for i in range(9)]
    paired = cf.paired_losses(rows, ["in_distribution"])
    assert set(paired) == {"in_distribution", "pooled"}
    assert (
        paired["pooled"][cf.PAIRED_CONDITIONS[1]]
        == paired["in_distribution"][cf.PAIRED_CONDITIONS[1]]
    )
    assert paired["pooled"][cf.PAIRED_CONDITIONS[0]] is None  # not in these rows
    text = "\n".join(cf.paired_lines(paired))
    assert "-33.3" in text and "3 lost, 0 gained" in text
