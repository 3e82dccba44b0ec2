"""The replicas of the paper's datasets: their counts, seeds, storage, resumption and rendering."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from model_export.datasets.garment_set import first_batch
from model_export.datasets.replicas import (
    DATASETS,
    main,
    read_manifest,
    replica_configs,
    synthesise,
)
from model_export.datasets.store import (
    hang_config,
    load_mesh,
    render_config,
    shard_path,
    stored_vertices,
)


def per_item(configs) -> dict[str, int]:
    return dict(Counter(c.item_id for c in configs))


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    """A store holding the first two random-grasp configurations, made through the CLI."""
    root = tmp_path_factory.mktemp("replicas")
    argv = ["--out", str(root / "replicas"), "--datasets", "random_grasp", "--limit", "2"]
    main([*argv, "--workers", "1", "--report", str(root / "datasets.json")])
    return root


def test_random_grasp_replica_has_the_papers_items_grasp_points_and_90_views():
    configs = replica_configs("random_grasp")
    assert len(configs) == 758
    items = {c.item_id: c.class_name for c in configs}
    assert Counter(items.values()) == {"pants": 3, "shirt": 3, "shorts": 3, "tshirt": 4, "towel": 3}
    grasp_points = {items[i]: n for i, n in per_item(configs).items()}
    assert grasp_points == {"pants": 59, "shirt": 74, "shorts": 20, "tshirt": 56, "towel": 25}
    assert {c.n_views for c in configs} == {90}
    assert {c.grasp_mode for c in configs} == {"random"}


def test_lowest_point_replica_has_20_sequences_per_item_and_lowest_point_and_40_views():
    configs = replica_configs("lowest_point")
    assert len(configs) == 720
    assert Counter(c.class_name for c in configs) == {
        "pants": 6 * 20, "shirt": 6 * 20, "shorts": 6 * 40, "tshirt": 6 * 40,
    }  # fmt: skip
    families = Counter((c.item_id, c.lowest_point) for c in configs)
    assert set(families.values()) == {20}
    classes = {c.item_id: c.class_name for c in configs}
    assert Counter(classes.values()) == {"pants": 6, "shirt": 6, "shorts": 6, "tshirt": 6}
    lowest_points = Counter(classes[item] for item, _ in families)
    assert lowest_points == {"pants": 6 * 1, "shirt": 6 * 1, "shorts": 6 * 2, "tshirt": 6 * 2}
    assert {c.n_views for c in configs} == {40}
    assert {c.grasp_mode for c in configs} == {"lowest"}


def test_unfolding_point_replica_has_15_sequences_on_each_lowest_point_item():
    configs = replica_configs("unfolding_point")
    assert len(configs) == 360
    assert set(per_item(configs).values()) == {15}
    lowest = replica_configs("lowest_point")
    assert {(c.item_id, c.item_seed) for c in configs} == {(c.item_id, c.item_seed) for c in lowest}
    assert {c.n_views for c in configs} == {40}
    assert {c.grasp_mode for c in configs} == {"unfolding"}


def test_item_seeds_are_unique_per_dataset_and_disjoint_from_every_other_dataset():
    seeds = {}
    for d in DATASETS:
        pairs = {(c.item_id, c.item_seed) for c in replica_configs(d)}
        assert len({seed for _, seed in pairs}) == len({item for item, _ in pairs}) == len(pairs)
        seeds[d] = {seed for _, seed in pairs}
    assert seeds["random_grasp"].isdisjoint(seeds["lowest_point"] | seeds["unfolding_point"])
    elsewhere = {c.item_seed for s in range(3) for c in first_batch(6, 2, seed=s)} | {990_001}
    elsewhere |= set(range(1000))  # the garment tests and benchmarks
    assert (seeds["random_grasp"] | seeds["lowest_point"]).isdisjoint(elsewhere)


def test_every_configuration_has_its_own_seeds_and_rig_seed():
    everything = [c for d in DATASETS for c in replica_configs(d)]
    keys = {(c.class_name, c.item_seed, c.grasp_mode, c.config_seed) for c in everything}
    assert len(keys) == len(everything) == 758 + 720 + 360
    assert len({c.rig_seed for c in everything}) == len(everything)


def test_unknown_dataset_is_refused():
    with pytest.raises(ValueError, match="unknown dataset"):
        replica_configs("kampouris")


def test_manifest_lists_every_configuration_of_every_dataset(store):
    manifest = read_manifest(store / "replicas" / "manifest.jsonl")
    assert manifest == [c for d in DATASETS for c in replica_configs(d)]
    first = json.loads((store / "replicas" / "manifest.jsonl").read_text().splitlines()[0])
    assert first["shard"] == "shards/random_grasp/rg-pants-0-00.npz"
    assert (first["item_seed"], first["config_seed"], first["rig_seed"]) == (10_000, 0, 10_000_000)


def test_manifest_entry_regenerates_the_identical_stored_mesh(store):
    entry = read_manifest(store / "replicas" / "manifest.jsonl")[1]
    vertices, faces = load_mesh(entry, store / "replicas")
    hung = hang_config(entry)
    np.testing.assert_array_equal(stored_vertices(hung).astype(np.float32), vertices)
    np.testing.assert_array_equal(hung.faces, faces)
    assert vertices.shape[0] > 500 and vertices[:, 2].min() < -0.5  # pants hang over half a metre


def test_report_counts_what_the_limited_run_stored(store):
    report = json.loads((store / "datasets.json").read_text())
    assert report["random_grasp"]["configurations_per_class"] == {"pants": 2}
    assert report["random_grasp"]["views_per_configuration"] == 90
    assert report["random_grasp"]["complete"] is False
    assert report["configurations_computed"] == 2 and report["configs_per_min"] > 0


def test_second_limited_run_hangs_nothing_and_leaves_the_shard_untouched(store):
    root = store / "replicas"
    shard = shard_path(root, replica_configs("random_grasp")[0])
    before = shard.read_bytes()
    run = synthesise(root, ("random_grasp",), workers=1, limit=2)
    assert (run.computed, run.already_stored) == (0, 2)
    assert shard.read_bytes() == before


def test_extending_a_limited_run_hangs_only_the_new_configuration(tmp_path, store):
    root = tmp_path / "replicas"
    src = store / "replicas"
    for path in src.rglob("*.npz"):
        target = root / path.relative_to(src)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(path.read_bytes())
    run = synthesise(root, ("random_grasp",), workers=1, limit=3)
    assert (run.computed, run.already_stored) == (1, 2)
    with np.load(shard_path(root, replica_configs("random_grasp")[0])) as shard:
        assert shard["item_config"].tolist() == [0, 1, 2]
        assert shard["vertices_gripper_m"].dtype == np.float16


def test_re_rendered_capture_has_the_configured_view_count_and_repeats(store):
    entry = replace(replica_configs("random_grasp")[0], width=160, height=120)
    capture = render_config(entry, store / "replicas")
    assert capture.depth_m.shape == (90, 120, 160)
    assert capture.T_world_gripper.shape == (90, 4, 4)
    assert np.count_nonzero(capture.depth_m) > 0.2 * capture.depth_m.size
    again = render_config(entry, store / "replicas")
    np.testing.assert_array_equal(capture.depth_m, again.depth_m)
