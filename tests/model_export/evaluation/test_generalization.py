"""The cross-design benchmark: its sources never reach a fit, and its reduced run reports them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from model_export.evaluation import generalization
from model_export.evaluation.sources import FOREIGN_SOURCES, SOURCES, Sizes, cases

REPO = Path(__file__).resolve().parents[3]


def test_every_test_source_is_disjoint_from_the_training_items():
    all_cases = cases(Sizes())
    train = {c.item for c in all_cases if c.source == "train"}
    assert train and all(not i.startswith("foreign-") for i in train)
    for source in SOURCES[1:]:
        items = {c.item for c in all_cases if c.source == source}
        assert items and not items & train, source
    foreign = {c.item for c in all_cases if c.source in FOREIGN_SOURCES}
    assert foreign == {c.item for c in all_cases if c.item.startswith("foreign-")}
    assert len({c.key for c in all_cases}) == len(all_cases)


def test_fitting_refuses_anything_but_the_training_source():
    (case,) = [c for c in cases(Sizes(foreign_seeds=1)) if c.source == "foreign_meshes"][:1]
    entry = generalization.Entry(case, np.zeros((64, 3), np.float32), np.zeros((1, 64, 64)), "x")
    with pytest.raises(ValueError, match="only the train source"):
        generalization.fit_methods([entry], bundle=None, cnn=None)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def reduced(tmp_path_factory):
    """The CI run of the benchmark, every fit recorded."""
    root = tmp_path_factory.mktemp("generalization")
    seen: dict[str, list] = {"svm_items": [], "cnn_sequences": [], "wide_items": []}
    real_svm, real_cnn = generalization.fit_svm, generalization.train_cnn
    real_wide = generalization.fit_recipe

    def wide(x, labels, groups, recipe, calibration, items=None):
        seen["wide_items"].append(len(labels))
        seen.setdefault("wide_item_names", []).append(set(map(str, items)))
        return real_wide(x, labels, groups, recipe, calibration, items)

    def svm(features, labels, items, *args, **kwargs):
        seen["svm_items"].append(set(items.tolist()))
        return real_svm(features, labels, items, *args, **kwargs)

    def cnn(sequences, *args, **kwargs):
        seen["cnn_sequences"].append(len(sequences))
        return real_cnn(sequences, *args, **kwargs)

    mp = pytest.MonkeyPatch()
    mp.setattr(generalization, "fit_svm", svm)
    mp.setattr(generalization, "train_cnn", cnn)
    mp.setattr(generalization, "fit_recipe", wide)
    try:
        report = generalization.main(
            ["--reduced", "--cache", str(root / "cache"), "--reports", str(root / "reports"),
             "--wide-cache", str(root / "wide_features"),
             "--bundle", str(REPO / "bundles" / "default"),
             "--paper-bundle", str(REPO / "bundles" / "paper"), "--workers", "2"]
        )  # fmt: skip
    finally:
        mp.undo()
    return root, report, seen


@pytest.mark.slow
def test_no_capture_of_a_test_source_reaches_any_fit(reduced):
    _, report, seen = reduced
    train_items = {c.item for c in cases(generalization.REDUCED) if c.source == "train"}
    assert len(seen["svm_items"]) == len(generalization.SVM_METHODS)
    assert all(items == train_items for items in seen["svm_items"])
    assert seen["cnn_sequences"] == [report["train"]["configurations"]]
    # The wide fits see the first shards of the wide set and nothing else.
    wide = report["train"]["wide_configurations"]
    assert 0 < wide <= 100 * generalization.REDUCED_WIDE_SHARDS
    assert seen["wide_items"] == [wide] * len(generalization.WIDE_METHODS)
    names = set().union(*seen["wide_item_names"])
    assert names and all(n.startswith("wide-") for n in names)


def test_the_wide_fit_refuses_anything_but_the_wide_set():
    tags = {"item": np.array(["wide-pants-3000000", "foreign-skirt"]), "label": np.array(["a"] * 2)}
    recipe = generalization.Candidate((), "logreg", 0.01)
    with pytest.raises(ValueError, match="only the wide training set"):
        generalization.fit_wide(np.zeros((2, 512)), tags, recipe, True, "none")


def test_the_wide_set_shares_no_item_with_any_benchmark_source():
    from model_export.datasets.wide_set import load_shard, shard_paths

    # A garment's shape follows from its class and item seed: compare those, not the names.
    benchmark = {(c.label, c.garment.item_seed) for c in cases(Sizes())
                 if hasattr(c.garment, "item_seed")}  # fmt: skip
    _, tags = load_shard(shard_paths(REPO / "data" / "wide_set")[0])
    wide = {(str(i).split("-")[1], int(str(i).split("-")[2])) for i in tags["item"]}
    assert len(benchmark) == 5 * (10 + 4 * 5) and len(wide) == 50
    assert not wide & benchmark
    assert not {f"{t}" for t in tags["family"]} - {"sewn", "rest_shape"}


@pytest.mark.slow
def test_the_reduced_report_scores_every_method_on_every_source(reduced):
    root, report, _ = reduced
    written = json.loads((root / "reports" / "generalization.json").read_text())
    assert set(written["sources"]) == set(SOURCES[2:])
    for source, by_method in {"in_distribution": written["in_distribution"],
                              **written["sources"]}.items():  # fmt: skip
        counts = by_method["_meta"]["per_class_configurations"]
        for method in report["methods"]:
            r = by_method[method]
            assert set(r["per_class"]) == {c for c, n in counts.items() if n}, source
            # The overall accuracy is the class accuracies weighted by the class counts.
            pooled = sum(counts[c] * a for c, a in r["per_class"].items()) / sum(counts.values())
            assert r["overall"] == pytest.approx(pooled, abs=1e-3)
    text = (root / "reports" / "generalization.md").read_text()
    assert "All data synthetic" in text and "test only" in text
    assert report["methods"] == list(generalization.ORDER)
    for source in written["sources"]:
        assert (root / "reports" / "figures" / f"generalization_{source}.png").stat().st_size > 0


def test_the_default_bundles_fit_and_choice_cannot_reach_the_foreign_meshes():
    from tests.test_architecture import _import_graph

    graph = _import_graph()

    def reachable(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for dep in graph[todo.pop()] - seen:
                seen.add(dep)
                todo.append(dep)
        return seen

    banned = {"model_export.datasets.foreign", "model_export.evaluation.sources"}
    for builder in ("model_export.bundles.wide", "model_export.datasets.wide_set"):
        assert graph[builder] and not reachable(builder) & banned, builder
    # The check sees real imports: the benchmark does reach them.
    assert reachable("model_export.evaluation.generalization") & banned == banned


def test_each_bundle_gets_its_own_figures_and_stays_loadable(tmp_path, tiny_bundle):
    import shutil

    from service.bundle import load_bundle

    folder = tmp_path / "bundle"
    shutil.copytree(tiny_bundle, folder)
    row = {"overall": 0.5, "per_class": {"pants": 0.5}, "ece": 0.1}
    report = {"command": "python -m model_export.evaluation.generalization",
              "in_distribution": {"default_bundle": {**row, "overall": 0.9}},
              "sources": {"foreign_meshes": {"default_bundle": row}}}  # fmt: skip
    generalization.attach_figures(report, {"default_bundle": folder})
    figures = json.loads((folder / "bundle.json").read_text())["provenance"]
    assert figures["cross_design_benchmark"]["in_distribution"] == {"overall": 0.9, "ece": 0.1}
    assert figures["cross_design_benchmark"]["foreign_meshes"] == row
    load_bundle(folder, threads=1)  # the hashes the manifest checks are untouched
