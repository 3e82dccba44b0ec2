"""Refinement's schedule is chosen on the product's own designs only, by the smear a pose
error leaves: zero for exact poses, zero for an offset all views share, the spread otherwise."""

from __future__ import annotations

import numpy as np
import pytest

from model_export.evaluation import refine_selection as rs
from model_export.evaluation.sources import FOREIGN_SOURCES, Sizes


def test_only_the_products_own_designs_are_chosen_on():
    assert not set(rs.SOURCES) & set(FOREIGN_SOURCES)
    picked = rs.selection_cases(Sizes())
    assert picked and {c.source for c in picked} == set(rs.SOURCES)
    per = {(c.source, c.label) for c in picked}
    assert len(picked) == len(per) * rs.PER_CLASS


def _poses(shifts: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (len(shifts), 1, 1))
    T[:, :3, 3] = shifts
    return T


def test_the_smear_is_what_differs_between_views():
    x = np.random.default_rng(0).normal(size=(200, 3)) * 0.2
    truth = _poses(np.zeros((4, 3)))
    assert rs.smear_mm(truth, truth, x) == (0.0, 0.0)
    common = rs.smear_mm(_poses(np.tile([0.01, 0.0, 0.0], (4, 1))), truth, x)
    assert common[0] == pytest.approx(0.0, abs=1e-9) and common[1] == pytest.approx(10.0)
    # two views 1 cm one way, two 1 cm the other: no common part, a 1 cm smear
    spread = rs.smear_mm(_poses(np.array([[0.01, 0, 0], [-0.01, 0, 0]] * 2)), truth, x)
    assert spread[0] == pytest.approx(10.0) and spread[1] == pytest.approx(0.0, abs=1e-9)
