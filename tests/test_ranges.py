"""docs/ranges.md (issue 14): every state's designed bound, and every observed extreme inside it."""

from __future__ import annotations

import math
import os

from firmware.estimation import Limits
from firmware.observers import Observers
from firmware.params import defaults
from host_tools.dev import ranges

DOC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs", "ranges.md")


def test_committed_table_has_every_extreme_inside_and_fault_runs():
    rows = [ln.split("|")[1:-1] for ln in open(DOC) if ln.startswith("| `")]
    assert len(rows) == len(ranges.designed(defaults()))
    for r in rows:
        assert len(r) == 12, r  # no stray '|' in a cell
        assert r[7].strip() == "yes" and r[11].strip() in ("yes", "-"), r
    assert "and 0 fault-matrix logs" not in open(DOC).read()  # make equiv's fault logs were folded in


def test_clamp_bounds_are_the_cores_own():
    p = defaults()
    lim, obs = Limits(p), Observers(p)
    b = {path: bound for path, _, bound, _ in ranges.designed(p)}
    assert (b["est.vartheta"], b["est.zeta_dot"], b["est.beta_dot"], b["est.p1"], b["est.x3"], b["est.tip_l"]) == \
        (lim.th, lim.zd, lim.bd, lim.p, lim.x3, lim.tip)
    assert (b["obs.z0"], b["obs.z2"], b["obs.z3"]) == (obs.y2_lim, obs.z2_lim, obs.y3_lim)


def test_filter_l1_gain_matches_the_continuous_filter():
    """The SVF's derivative: l1 norm 2 w / e for the continuous critically damped filter (backward Euler is
    a little below it); its output's impulse response is positive (norm 1: no overshoot)."""
    w = 40.0
    y, yd = ranges._svf_l1(w)
    assert abs(y - 1.0) < 1e-6
    assert 0.9 * 2 * w / math.e < yd <= 2 * w / math.e
