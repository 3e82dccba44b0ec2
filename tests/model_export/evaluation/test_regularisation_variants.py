"""The regularisation variants, on two shards: each scored on every held-out group, the shipped
seed ensemble the rule's reference and the first row; the corrupted copies as documented."""

from __future__ import annotations

import numpy as np
import pytest

from model_export.evaluation.regularisation_variants import (
    COPIES,
    DROP_RATE,
    SHIPPED,
    VARIANTS,
    corrupted,
    main,
    parts,
)
from tests.model_export.evaluation.variant_study import check_variant_report


def test_every_variant_is_scored_on_the_held_out_groups(tmp_path):
    out = tmp_path / "regularisation_variants.json"
    report = main(["--shards", "2", "--out", str(out)])
    check_variant_report(report, list(VARIANTS), SHIPPED, out)


def test_the_copies_are_corrupted_as_named_and_seeded():
    z = np.random.default_rng(1).normal(size=(400, parts()[-1].stop)).astype(np.float32)
    for kind in ("columns", "blocks", "noise"):
        c = corrupted(z, kind)
        assert c.shape == (COPIES * len(z), z.shape[1]) and c.dtype == z.dtype
        assert np.array_equal(c, corrupted(z, kind))  # seeded
        assert not np.array_equal(c[: len(z)], z)
    dropped = corrupted(z, "columns")[: len(z)] == 0
    assert abs(dropped.mean() - DROP_RATE) < 0.01
    blocks = corrupted(z, "blocks")
    for row, original in zip(blocks[: len(z)], z, strict=True):
        zeroed = [bool((row[cols] == 0).all()) for cols in parts()]
        assert sum(zeroed) == 1  # exactly one part dropped
        kept = np.concatenate([row[c] for c, z0 in zip(parts(), zeroed, strict=True) if not z0])
        assert np.array_equal(
            kept,
            np.concatenate([original[c] for c, z0 in zip(parts(), zeroed, strict=True) if not z0]),
        )
    with pytest.raises(ValueError, match="unknown corruption"):
        corrupted(z, "rotation")
