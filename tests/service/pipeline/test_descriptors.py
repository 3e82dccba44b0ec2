"""Hand-made descriptors: sizes in metres against a known sheet, and the subset they use."""

from __future__ import annotations

import numpy as np
import pytest

from service.pipeline.descriptors import (
    DESCRIPTOR_POINTS,
    SIZE_BANDS,
    describe,
    descriptor_points,
    fpfh_descriptor,
    size_descriptor,
)


def _sheet(width_m: float, height_m: float, n: int, seed: int = 0) -> np.ndarray:
    """A flat sheet hanging below the gripper in the x-z plane, points uniform on it."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-width_m / 2, width_m / 2, n)
    z = rng.uniform(-height_m, 0.0, n)
    return np.stack([x, np.zeros(n), z], axis=1)


def test_size_of_a_hanging_sheet_is_its_height_and_width_in_metres():
    d = size_descriptor(_sheet(0.4, 0.8, 20000))
    assert d.shape == (7 + SIZE_BANDS,)
    assert d[0] == pytest.approx(0.98 * 0.8, abs=0.01)  # 1st to 99th percentile
    assert d[1] == pytest.approx(0.99 * 0.8, abs=0.01)  # depth below the gripper
    # Horizontal standard deviations: none across the sheet, width/sqrt(12) along it.
    assert d[2] == pytest.approx(0.0, abs=1e-6)
    assert d[3] == pytest.approx(0.4 / np.sqrt(12), rel=0.03)
    # Every band reaches 90 % of the half width from the axis.
    assert np.allclose(d[7:], 0.9 * 0.2, atol=0.01)


def test_size_scales_with_the_garment_and_fpfh_does_not_see_the_count():
    small, large = _sheet(0.3, 0.5, 5000), _sheet(0.6, 1.0, 5000)
    assert size_descriptor(large)[0] == pytest.approx(2 * size_descriptor(small)[0], rel=0.02)
    dense, sparse = _sheet(0.5, 0.8, 40000, seed=1), _sheet(0.5, 0.8, DESCRIPTOR_POINTS, seed=2)
    a = describe(dense, ("fpfh",))
    b = describe(sparse, ("fpfh",))
    # Both are described on 2,048 points, so a full fused cloud and a stored one agree.
    assert np.abs(a - b).max() < 0.1 * np.abs(a).max()


def test_descriptor_points_keeps_small_clouds_whole_and_subsamples_large_ones_by_seed():
    small = _sheet(0.4, 0.8, 100)
    assert np.array_equal(descriptor_points(small), small)
    big = _sheet(0.4, 0.8, 10000)
    a, b = descriptor_points(big, seed=3), descriptor_points(big, seed=3)
    assert a.shape == (DESCRIPTOR_POINTS, 3) and np.array_equal(a, b)
    assert not np.array_equal(a, descriptor_points(big, seed=4))


def test_describe_concatenates_in_the_order_named_and_refuses_unknown_names():
    cloud = _sheet(0.4, 0.8, 3000)
    both = describe(cloud, ("size", "fpfh"))
    subset = descriptor_points(cloud)
    assert np.allclose(both, np.concatenate([size_descriptor(subset), fpfh_descriptor(subset)]))
    assert describe(cloud, ()).shape == (0,)
    with pytest.raises(ValueError, match="unknown descriptors"):
        describe(cloud, ("colour",))


def test_a_bundle_naming_descriptors_appends_them_after_the_encoder_feature(tiny_bundle):
    import json
    from dataclasses import replace

    from service.bundle import load_bundle
    from service.pipeline.flow import Preprocessing, Timings, cloud_feature

    bundle = load_bundle(tiny_bundle, threads=1)
    prep = replace(bundle.preprocessing, descriptors=("size", "fpfh"))
    cloud = _sheet(0.4, 0.8, 5000).astype(np.float32)
    plain = cloud_feature(cloud, bundle.encoder, bundle.preprocessing)
    timings = Timings()
    full = cloud_feature(cloud, bundle.encoder, prep, timings)
    assert plain.shape == (512,) and full.shape == (512 + 7 + SIZE_BANDS + 66,)
    assert np.array_equal(full[:512], plain)
    # The very bits of describing the cloud alone.
    assert np.array_equal(full[512:], describe(cloud, ("size", "fpfh")))
    assert {"encode", "describe"} <= set(timings.ms)
    # The manifest stores the names as a JSON list; they come back as the same settings.
    assert Preprocessing.from_dict(json.loads(json.dumps(prep.to_dict()))) == prep
