"""The side-by-side benchmark's helpers: its K=V settings and its per-process counters."""

from __future__ import annotations

import os

import numpy as np
import pytest

from benchmarks.side_by_side import environment, process_counters


def test_settings_are_read_as_key_value_pairs_and_anything_else_is_refused():
    assert environment(["GARMENT_WARM_UP_FULL_SIZE=false", "X=a=b", "EMPTY="]) == {
        "GARMENT_WARM_UP_FULL_SIZE": "false", "X": "a=b", "EMPTY": ""
    }  # fmt: skip
    for bad in (["NOVALUE"], ["=x"]):
        with pytest.raises(SystemExit, match="not K=V"):
            environment(bad)


def test_the_counters_of_a_process_grow_with_its_work():
    faults0, cpu0 = process_counters(os.getpid())
    block = np.ones(64 << 20, np.uint8)  # 64 MiB touched anew: page faults and CPU time
    for _ in range(20):
        block += 1
    faults1, cpu1 = process_counters(os.getpid())
    assert faults1 > faults0 and cpu1 > cpu0  # (huge pages: a few dozen faults, not 16,384)
