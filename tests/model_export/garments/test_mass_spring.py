"""The second cloth model: a stable, pinned, strain-limited mass-spring network."""

import numpy as np
import pytest

from model_export.garments.cloth import edge_strain, settle_hanging
from model_export.garments.hanging import DEFAULT_SIM, make_item
from model_export.garments.mass_spring import SpringConfig, hang_with_springs, settle_with_springs


@pytest.fixture(scope="module")
def towel():
    return make_item("towel", 2)


def test_a_sheet_pinned_at_a_corner_falls_below_the_pin_and_stays_finite(towel):
    x0 = towel.rest_vertices_m
    pin = int(np.argmax(x0[:, 2] - x0[:, 0]))
    x, frames, _ = settle_with_springs(towel.cloth, x0, pin, SpringConfig(max_frames=120))
    assert np.isfinite(x).all() and frames <= 120
    np.testing.assert_array_equal(x[pin], x0[pin])
    assert (x[:, 2] <= x0[pin, 2] + 1e-9).mean() > 0.99  # gravity wins over the springs


def test_the_strain_limit_bounds_the_stretch(towel):
    strain = edge_strain(towel.cloth, hang_with_springs(towel, "random", 0).vertices_gripper_m)
    cfg = SpringConfig()
    assert np.percentile(strain, 99) <= 2 * cfg.max_strain
    assert np.abs(strain).mean() < cfg.max_strain


def test_from_the_same_start_and_pin_it_drapes_unlike_the_xpbd_solver(towel):
    x0 = towel.rest_vertices_m
    pin = int(np.argmax(x0[:, 2] - x0[:, 0]))
    springs, _, _ = settle_with_springs(towel.cloth, x0, pin)
    xpbd, _, _ = settle_hanging(towel.cloth, x0, pin, DEFAULT_SIM)
    assert np.abs(springs - xpbd).mean() > 0.01  # another model, another shape
