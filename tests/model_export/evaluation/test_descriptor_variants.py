"""The descriptor variants, on two shards: every variant scored on every held-out group, the
shipped features the reference and the first row; the candidate descriptors on clouds whose
answer is known."""

from __future__ import annotations

import numpy as np

from model_export.evaluation.descriptor_variants import (
    PROFILE_BANDS,
    SHIPPED,
    TOPOLOGY_BANDS,
    height_profile,
    main,
    slice_topology,
)
from tests.model_export.evaluation.variant_study import check_variant_report


def _two_legs(rng: np.random.Generator) -> np.ndarray:
    """Two vertical tubes 20 cm apart (radius 5 cm, 80 cm long), hanging below z = 0."""
    parts = []
    for x0 in (-0.1, 0.1):
        a = rng.uniform(0, 2 * np.pi, 1000)
        z = rng.uniform(-0.8, 0.0, 1000)
        parts.append(np.stack([x0 + 0.05 * np.cos(a), 0.05 * np.sin(a), z], 1))
    return np.concatenate(parts)


def test_slice_topology_counts_two_legs_and_one_sheet():
    rng = np.random.default_rng(0)
    legs = slice_topology(_two_legs(rng))
    sheet = np.stack([rng.uniform(-0.3, 0.3, 2000), np.zeros(2000), rng.uniform(-0.8, 0, 2000)], 1)
    flat = slice_topology(sheet)
    assert legs.shape == flat.shape == (TOPOLOGY_BANDS * 2 * 3,)
    counts_legs, counts_sheet = legs[0::3], flat[0::3]
    assert np.all(counts_legs == 2) and np.all(counts_sheet == 1)
    assert np.allclose(legs[1::3], 0.5, atol=0.1)  # each leg about half of its band


def test_height_profile_tells_a_flat_sheet_from_a_tube():
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 2 * np.pi, 2000)
    tube = np.stack([0.1 * np.cos(a), 0.1 * np.sin(a), rng.uniform(-0.8, 0, 2000)], 1)
    sheet = np.stack([rng.uniform(-0.3, 0.3, 2000), rng.normal(0, 0.005, 2000),
                      rng.uniform(-0.8, 0, 2000)], 1)  # fmt: skip
    t, s = height_profile(tube), height_profile(sheet)
    assert t.shape == (3 * PROFILE_BANDS,)
    assert np.isclose(t[:PROFILE_BANDS].sum(), 0.98, atol=0.02)  # the 1st-99th percentiles
    flatness_tube, flatness_sheet = t[2 * PROFILE_BANDS :], s[2 * PROFILE_BANDS :]
    assert flatness_tube.min() > 0.7 and flatness_sheet.max() < 0.1


def test_every_variant_is_scored_on_the_held_out_groups(tmp_path):
    out = tmp_path / "descriptor_variants.json"
    report = main(["--shards", "2", "--out", str(out)])
    names = [r["variant"] for r in report["variants"]]
    assert len(names) == 6
    check_variant_report(report, names, SHIPPED, out)
    for matrix in report["confusions"][SHIPPED].values():
        assert len(matrix) == len(report["classes"])
    assert isinstance(report["cheaper_adopted"], bool)
