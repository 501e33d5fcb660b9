"""Tracking-error indices (sim_target.metrics): definitions checked against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_target import metrics as m


def test_hand_computed_indices():
    e = np.array([0.1, -0.3, 0.2, -0.2])
    idx = m.error_indices(e)
    assert idx.me == pytest.approx(0.3)
    assert idx.mu == pytest.approx(0.2)
    # |e| = .1 .3 .2 .2, deviations -.1 .1 0 0 -> var = 0.02/4
    assert idx.sigma == pytest.approx(math.sqrt(0.005))
    assert idx.rms == pytest.approx(math.sqrt((0.01 + 0.09 + 0.04 + 0.04) / 4))
    assert idx.n == 4


def test_sine_error_ratios():
    # near-sinusoidal error: mu = (2/pi) Me, sigma = sqrt(1/2 - 4/pi^2) Me = 0.308 Me, rms = Me/sqrt(2)
    t = np.arange(0, 10.0, 1e-4)
    e = 0.5 * np.sin(2 * math.pi * t)
    idx = m.error_indices(e)
    assert idx.mu == pytest.approx(2 / math.pi * 0.5, rel=1e-4)
    assert idx.sigma == pytest.approx(math.sqrt(0.5 - 4 / math.pi**2) * 0.5, rel=1e-3)
    assert idx.rms == pytest.approx(0.5 / math.sqrt(2), rel=1e-4)


def test_share_within_band_inclusive():
    e = np.array([0.0, 0.05, -0.10, 0.2, -0.3, 0.25])
    assert m.share_within(e, 0.10) == pytest.approx(3 / 6)
    assert m.share_within(e, 0.25) == pytest.approx(5 / 6)
    th = m.tip_height_metrics(e)
    assert th["f10"] == pytest.approx(0.5)
    assert th["f25"] == pytest.approx(5 / 6)
    assert th["rms_m"] == pytest.approx(float(np.sqrt(np.mean(e**2))))


def test_window_selects_samples():
    t = np.arange(10) * 1.0
    e = np.where(t < 5, 10.0, 1.0)
    idx = m.error_indices(e, t, window=(5.0, None))
    assert idx.me == 1.0 and idx.n == 5
    idx = m.error_indices(e, t, window=(None, 4.0))
    assert idx.me == 10.0 and idx.n == 5
    assert m.rms(e, t, window=(2.0, 2.0)) == 10.0


def test_roll_metrics_deg():
    d = m.roll_metrics_deg(np.array([math.pi / 180, -2 * math.pi / 180]))
    assert d["Me_deg"] == pytest.approx(2.0)
    assert d["mu_deg"] == pytest.approx(1.5)
    assert d["sigma_deg"] == pytest.approx(0.5)


@pytest.mark.parametrize("call, msg", [
    (lambda: m.error_indices([]), "empty"),
    (lambda: m.error_indices([1.0, float("nan")]), "non-finite"),
    (lambda: m.error_indices([[1.0]]), "1-D"),
    (lambda: m.error_indices([1.0, 2.0], window=(0, 1)), "needs the time base"),
    (lambda: m.error_indices([1.0, 2.0], [0.0], window=(0, 1)), "samples"),
    (lambda: m.error_indices([1.0, 2.0], [0.0, 1.0], window=(5, None)), "no samples in the window"),
    (lambda: m.error_indices([1.0, 2.0], [0.0, 1.0], window=(1, 0)), "before its start"),
    (lambda: m.share_within([1.0], 0.0), "positive"),
    (lambda: m.error_indices([1.0, float("inf")], nan="bogus"), "nan must be"),
])
def test_errors_name_the_problem(call, msg):
    with pytest.raises(m.MetricsError, match=msg):
        call()


def test_nan_omit_counts_dropped():
    idx = m.error_indices([1.0, float("nan"), -3.0], nan="omit")
    assert idx.n == 2 and idx.n_dropped == 1 and idx.me == 3.0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=200))
def test_properties(xs):
    idx = m.error_indices(xs)
    assert 0 <= idx.mu <= idx.me + 1e-12
    assert idx.sigma >= 0
    # rms^2 = mu^2 + sigma^2 (population forms)
    assert idx.rms**2 == pytest.approx(idx.mu**2 + idx.sigma**2, rel=1e-9, abs=1e-9)
    assert 0.0 <= m.share_within(xs, 0.1) <= 1.0
    assert m.share_within(xs, idx.me + 1.0) == 1.0
