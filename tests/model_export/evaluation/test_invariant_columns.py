"""The invariant-columns study, on two shards: each variant scored on every held-out group, the
shipped seed ensemble the rule's reference; a column's shift measured as documented."""

from __future__ import annotations

import numpy as np

from model_export.evaluation.invariant_columns import (
    SHIPPED,
    VARIANTS,
    column_shift,
    kept_columns,
    main,
)
from tests.model_export.evaluation.variant_study import check_variant_report


def test_every_variant_is_scored_on_the_held_out_groups(tmp_path):
    out = tmp_path / "invariant_columns.json"
    report = main(["--shards", "2", "--out", str(out)])
    check_variant_report(report, list(VARIANTS), SHIPPED, out)


def test_the_column_that_moves_with_the_domain_is_dropped_first():
    rng = np.random.default_rng(0)
    n = 600
    labels = rng.integers(0, 3, n).astype(str)
    domains = rng.integers(0, 2, n).astype(str)
    x = rng.normal(size=(n, 5))
    x[:, 1] += labels.astype(int)  # tells the class, the same in both domains
    x[:, 3] += 2.0 * domains.astype(int)  # tells the domain
    shift = column_shift(x, labels, domains)
    assert int(np.argmax(shift)) == 3 and shift[1] < shift[3] / 10
    assert list(kept_columns(x, labels, domains, 0.2)) == [0, 1, 2, 4]
    assert list(kept_columns(x, labels, domains, 0.0)) == [0, 1, 2, 3, 4]
    # One domain alone has no shift to measure.
    assert not column_shift(x, labels, np.zeros(n).astype(str)).any()
