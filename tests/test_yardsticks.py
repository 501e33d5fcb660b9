"""Issue 28 items 2-3: the field's yardsticks (tip-height RMS, f10, f25, hockley) in every compare, and the
oscillation verdict that needs no saturation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from host_tools.sim import compare as cmp
from sim_target import lockstep as L
from sim_target.metrics import HOCKLEY_BANDS_M, field_yardsticks, hockley_score, oscillation, quality_verdict
from sim_target.params import load_plant


def test_hockley_bands_and_weights():
    assert [b for b, _ in HOCKLEY_BANDS_M] == sorted(b for b, _ in HOCKLEY_BANDS_M)
    e = np.array([0.0, 0.05, 0.07, 0.2, 0.4, 0.9])     # one sample in each band, edges inclusive
    assert hockley_score(e) == pytest.approx(100 * (1 + 1 + 0.75 + 0.4 + 0.1 + 0) / 6)
    assert hockley_score(np.zeros(10)) == 100.0 and hockley_score(np.full(10, 0.6)) == 0.0


def test_field_yardsticks_per_tip_and_a_commanded_tilt_is_not_an_error():
    t = 2 * math.pi * np.arange(1000) / 100.0          # ten whole periods
    tl = 0.8 + 0.08 * np.sin(t)                        # within 10 cm, RMS 8/sqrt2 cm
    tr = np.full_like(t, 0.8 + 0.3)                   # 30 cm high: outside f25
    y = field_yardsticks(tl, tr, target_height_m=0.8)
    assert y["left"]["rms_cm"] == pytest.approx(8 / math.sqrt(2), rel=0.01) and y["left"]["f10"] == 1.0
    assert y["right"]["f25"] == 0.0 and y["right"]["hockley"] == pytest.approx(10.0)
    # the lab's sine reference tilts the boom on purpose: with it taken out the tips are on target
    tilt = 0.05 * np.sin(t)
    s = 14.0
    y = field_yardsticks(0.8 - s * np.sin(tilt), 0.8 + s * np.sin(tilt), tilt_ref_rad=tilt, half_span_m=s)
    assert y["left"]["rms_cm"] < 1e-9 and y["right"]["hockley"] == 100.0


def _t(n=20000):
    return np.arange(n) * 1e-3


def test_an_unsaturated_line_is_an_oscillation_broadband_forced_and_chirp_are_not():
    t = _t()
    rng = np.random.default_rng(3)
    broad = np.cumsum(rng.normal(size=t.size)) * 0.005         # a random walk (0.18 V std): falls with frequency
    line = 0.2 * np.sin(2 * math.pi * 2.7 * t)                  # 0.2 V at 2.7 Hz, 2 % of the valve's range
    o = oscillation(broad + line, 1e-5 * broad)
    assert o["oscillating"] and o["osc_channel"] == "u" and abs(o["osc_hz"] - 2.7) < 0.25
    assert quality_verdict({"limit_cycle": False}, o) == "oscillating"
    assert not oscillation(broad, 1e-5 * broad)["oscillating"]
    # the same line in the roll error alone (the command quiet) counts too
    o = oscillation(0.01 * broad, math.radians(0.02) * np.sin(2 * math.pi * 4.0 * t))
    assert o["oscillating"] and o["osc_channel"] == "roll error"
    # forced: the chassis rolls at 2.7 Hz (a bench sine), the command answers it: not an oscillation
    assert not oscillation(broad + line, 1e-5 * broad, phi=0.01 * np.sin(2 * math.pi * 2.7 * t))["oscillating"]
    # a chirp sweeps through the band: no line persists at one frequency
    f = 0.3 + (3.0 - 0.3) * t / t[-1]
    chirp = 0.5 * np.sin(2 * math.pi * np.cumsum(f) * 1e-3)
    assert not oscillation(chirp + broad, 1e-5 * broad)["oscillating"]
    # too small to matter: below the amplitude floor
    assert not oscillation(0.01 * np.sin(2 * math.pi * 2.7 * t), np.zeros_like(t))["oscillating"]


def test_compare_reports_yardsticks_verdict_and_ratio_to_the_strongest_fair_baseline():
    doc = cmp.compare("field", ("nrcdc", "flci"), duration_s=4.0, jobs=1, progress=False)
    for name, m in doc["controllers"].items():
        # ACTIVE from the end of the first ARM's test stroke (0.3 s + 0.47 s) to the end: 3230 ticks
        md = m["modes"]
        assert m["verdict"] == "ok" and md.get("TEST", 0) > 400 and md.get("ACTIVE", 0) > 3150, (name, md)
        assert "SAFE" not in md and "DEGRADED" not in md, (name, md)
        for side in ("left", "right"):
            tp = m["tips"][side]
            assert 0 < tp["rms_cm"] < 20 and 0 <= tp["f10"] <= tp["f25"] <= 1 and 0 <= tp["hockley"] <= 100
    rk = doc["ranking"]
    assert rk["strongest_fair"] == "flci" and rk["ratio_to_strongest_fair"]["flci"] == 1.0
    text = cmp.table(doc)
    assert "hockley" in text and "strongest fair baseline: flci" in text and "verdict" in text


def test_an_unsaturated_closed_loop_oscillation_fails_the_verdict():
    """field24 with the field machine's D2 observer (L2 = 200) rings at ~2.8 Hz without saturating
    (docs/control_quality.md section 4): the verdict says so, the saturation flag does not."""
    cfg = L.RunConfig("field", "nrcdc", duration_s=18.0, plant_file="field24")  # window 10-18 s: 3 segments
    cfg.calibration = {**L.controller_params(load_plant("field24"), cfg), "ftdo_l2": 200.0}
    m = L.run(cfg).summary()["metrics"]
    assert m["modes"].get("ACTIVE", 0) > 17000
    assert m["sat_pct"] < 1.0 and not m["limit_cycle"]
    assert m["oscillating"] and m["verdict"] == "oscillating" and 2.3 < m["osc_hz"] < 3.3, m
