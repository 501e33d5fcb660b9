"""Spray deposition and the Table 4 CV."""

from __future__ import annotations

import pytest

from sim_target.params import load_plant
from sim_target.spray import POSITIONS_M, cv_table, nozzle_positions, rigid_cv


def test_nozzles_every_half_metre_symmetric():
    x = nozzle_positions(6.0)
    assert len(x) == 24 and x[0] == pytest.approx(-5.75) and x[-1] == pytest.approx(5.75)


@pytest.mark.parametrize("name", ["lab", "field"])
def test_level_boom_at_nominal_height_is_uniform(name):
    p = load_plant(name).nominal
    h = p.pivot_height_m - p.pendulum_length_m            # boom line above level ground
    cv = cv_table([h] * 300, [h] * 300, 0.01, 4.0 / 3.6, p.half_span_m)
    assert set(cv) == set(POSITIONS_M)
    assert max(cv.values()) < 5.0


def test_low_boom_stripes():
    cv = cv_table([0.25] * 300, [0.25] * 300, 0.01, 4.0 / 3.6, 6.0)
    assert min(cv.values()) > 10.0                        # the fans no longer overlap enough


def test_rigid_boom_cv_grows_outwards_in_the_field():
    cv = rigid_cv("field", seed=1, duration_s=60.0)
    assert cv["L2"] < cv["L3"] < cv["L4"]
    assert cv["R2"] < cv["R3"] < cv["R4"]
