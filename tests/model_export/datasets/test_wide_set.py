"""The wide training set: drawn from its index, stored compactly, resumable."""

import numpy as np

from model_export.datasets.wide_set import (
    DRAW2_START,
    ITEM_SEED_BASE,
    config_of,
    dequantise,
    load_wide_set,
    quantise,
    synthesise,
)
from model_export.evaluation.sources import Sizes, cases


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
