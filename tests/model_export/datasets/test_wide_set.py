"""The wide training set: drawn from its index, stored compactly, resumable."""

import numpy as np
import pytest

from model_export.datasets.wide_set import (
    DRAW2_START,
    DRAW3_START,
    DRAW4_START,
    ITEM_SEED_BASE,
    config_of,
    dequantise,
    load_shard,
    load_wide_set,
    make_row,
    quantise,
    shard_paths,
    synthesise,
    turn_prefix,
)
from model_export.evaluation.sources import Sizes, cases
from service.pipeline.capture import Capture, Intrinsics
from service.pipeline.session import turn_coverage_deg
from tests.conftest import REPO


def test_its_items_never_meet_a_benchmark_item():
    wide = {f"{config_of(i)['label']}-{config_of(i)['item_seed']}" for i in range(2000)}
    benchmark = {c.item for c in cases(Sizes())}
    assert (
        not wide & benchmark and min(config_of(i)["item_seed"] for i in range(9)) >= ITEM_SEED_BASE
    )


def test_the_draws_cover_every_family_solver_and_rig_at_the_stated_rates():
    draws = [config_of(i) for i in range(3000)]
    share = lambda key, value: np.mean([d[key] == value for d in draws])  # noqa: E731
    assert abs(share("family", "rest_shape") - 0.3) < 0.04
    assert abs(share("rig", "second") - 0.4) < 0.04
    assert 0.1 < share("solver", "mass_spring") < 0.25
    assert abs(np.mean([d["max_frames"] is not None for d in draws]) - 0.3) < 0.04


def test_the_second_draw_starts_at_its_index_and_is_half_rest_shapes():
    first = [config_of(i) for i in range(DRAW2_START - 2000, DRAW2_START)]
    second = [config_of(i) for i in range(DRAW2_START, DRAW2_START + 2000)]
    assert {d["draw"] for d in first} == {1} and {d["draw"] for d in second} == {2}
    assert abs(np.mean([d["family"] == "rest_shape" for d in second]) - 0.5) < 0.04
    assert abs(np.mean([d["rig"] == "second" for d in second]) - 0.4) < 0.04


def test_quantised_points_come_back_within_half_a_step_of_their_box():
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.3, -0.2, -1.4], [0.3, 0.25, 0.0], (2048, 3))
    q, bbox = quantise(points)
    step = (bbox[1].astype(np.float64) - bbox[0]) / 65535
    error = np.abs(dequantise(q, bbox) - points)
    assert np.all(error <= 0.5 * step + 1e-6) and q.dtype == np.uint16


def test_a_tiny_run_stores_hanging_clouds_and_resumes(tmp_path):
    assert synthesise(tmp_path, target=2, shard=2, minutes=10, workers=1) == 2
    assert synthesise(tmp_path, target=2, shard=2, minutes=10, workers=1) == 0  # resumed
    clouds, tags = load_wide_set(tmp_path)
    assert len(clouds) == 2 and all(c.shape == (2048, 3) for c in clouds)
    assert list(tags["index"]) == [0, 1] and set(tags["label"]) == {"pants"}
    assert all(np.ptp(c[:, 2]) > 0.2 and c[:, 2].max() < 0.1 for c in clouds)  # hanging below


def test_first_makes_only_the_shards_from_it_on(tmp_path):
    with pytest.raises(ValueError, match="multiple"):
        synthesise(tmp_path, target=4, shard=2, minutes=10, workers=1, first=3)
    assert synthesise(tmp_path, target=4, shard=2, minutes=10, workers=1, first=2) == 2
    assert [p.name for p in shard_paths(tmp_path)] == ["shard-00001.npz"]
    assert list(load_wide_set(tmp_path)[1]["index"]) == [2, 3]


def test_the_third_draw_keeps_a_partial_turn_on_half_and_leaves_every_earlier_draw_whole():
    third = [config_of(i) for i in range(DRAW3_START, DRAW3_START + 2000)]
    assert {d["draw"] for d in third} == {3}
    partial = [d["turn_deg"] for d in third if d["turn_deg"] is not None]
    assert abs(len(partial) / len(third) - 0.5) < 0.04 and min(partial) >= 150.0
    assert max(partial) <= 330.0
    assert abs(np.mean([d["family"] == "rest_shape" for d in third]) - 0.5) < 0.04
    assert all(config_of(i)["turn_deg"] is None for i in range(DRAW3_START - 500, DRAW3_START))


def test_stored_configurations_are_what_their_index_still_draws():
    root = REPO / "data" / "wide_set"
    paths = shard_paths(root)
    # A shard of each committed draw: the first, the second and the fourth (the sketches).
    for path in (paths[0], paths[DRAW2_START // 100], root / f"shard-{DRAW4_START // 100:05d}.npz"):
        _, tags = load_shard(path)
        for j, i in enumerate(tags["index"]):
            c = config_of(int(i))
            assert [str(c[f]) for f in ("label", "family", "solver", "rig", "grasp")] == [
                str(tags[f][j]) for f in ("label", "family", "solver", "rig", "grasp")
            ]
            assert tags["item"][j] == f"wide-{c['label']}-{c['item_seed']}"


def _turning(n: int, step_deg: float) -> Capture:
    a = np.radians(np.arange(n) * step_deg)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a)
    return Capture(np.ones((n, 4, 4), np.float32), Intrinsics(2.0, 2.0, 1.5, 1.5, 4, 4),
                   np.tile(np.eye(4), (n, 1, 1)), T)  # fmt: skip


def test_a_turn_prefix_covers_at_most_its_angle_and_keeps_six_frames_at_least():
    whole = _turning(36, 10.0)
    part = turn_prefix(whole, 155.0)
    assert len(part.depth) == 16 and turn_coverage_deg(part.T_world_gripper) == 150.0
    assert np.array_equal(part.T_world_gripper, whole.T_world_gripper[:16])
    assert len(turn_prefix(whole, 20.0).depth) == 6  # the floor
    assert len(turn_prefix(whole, 360.0).depth) == 36


def test_a_third_draw_rest_shape_with_a_partial_turn_hangs_and_fuses():
    i = next(i for i in range(DRAW3_START, DRAW3_START + 100)
             if config_of(i)["family"] == "rest_shape" and config_of(i)["turn_deg"])  # fmt: skip
    row = make_row(i)
    assert row["draw"] == 3 and row["n_fused"] > 0 and row["q"].shape == (2048, 3)


def test_the_fourth_draw_is_all_sketched_and_every_earlier_draw_stays_as_it_was():
    fourth = [config_of(i) for i in range(DRAW4_START, DRAW4_START + 1000)]
    assert {d["draw"] for d in fourth} == {4} and {d["family"] for d in fourth} == {"sketched"}
    assert {d["solver"] for d in fourth} == {"xpbd"}
    assert {d["grasp"] for d in fourth} == {"random", "lowest"}
    partial = np.mean([d["turn_deg"] is not None for d in fourth])
    assert abs(partial - 0.5) < 0.05
    earlier = [config_of(i) for i in range(DRAW4_START - 300, DRAW4_START)]
    assert {d["draw"] for d in earlier} == {3} and "sketched" not in {d["family"] for d in earlier}


def test_a_fourth_draw_sketch_hangs_and_fuses():
    row = make_row(DRAW4_START + 8)  # a towel: the quickest to hang
    assert row["family"] == "sketched" and row["label"] == "towel"
    assert row["n_fused"] > 0 and row["q"].shape == (2048, 3)
