"""The fault-injection matrix (host_tools.sim.faults), one test per case, plus the harness's own checks.

Each case is a closed-loop lockstep SIL run (field scenario, NRCDC) through the real drivers with the fault
injected on the real data path after settling; ``run_case`` asserts no escaped exception, a finite and
bounded valve command, the designed mode within 50 ms of the fault becoming detectable, tips clear of the
ground and SAFE left only by an explicit reset (refused while the fault is present, for the reset subset).
Every case's recorded controller inputs then go through the Python and the C core (issue 14).
"""

from __future__ import annotations

import argparse
import json

import pytest

from firmware import seamlog
from host_tools.dev import core_equiv
from host_tools.sim import faults as F

pytestmark = pytest.mark.sil


@pytest.fixture(scope="module", autouse=True)
def _resource_tracker():
    """multiprocessing's resource tracker lives as long as this process: start it before the leak check."""
    from multiprocessing import resource_tracker
    resource_tracker.ensure_running()


# the +/-30 % model variants of the runaway cases: seed 1 here, seeds 2 and 3 in `boom-sim faults`
TESTED = [n for n in F.CASES if not (n.endswith("_pe30_s2") or n.endswith("_pe30_s3"))]


# the clock-shifted replay (the run starts 5 s before the uint32 clock wraps: the wrap falls at 5 s, inside
# the reaction) for a fault of each kind: critical latched, degrading, the motion monitor
WRAP = ("stroke_stuck", "press_a_off", "stroke_polarity_flip")


# the Python core's closed-loop reactions by case, kept for test_c_core_closed_loop_same_reaction (this module is
# one xdist group, tests/conftest.py; a run logs nothing into its result, so the logged run is the same run)
_PY_REACTION: dict[str, tuple] = {}


@pytest.mark.parametrize("name", TESTED)
def test_fault_case(name, tmp_path):
    """The case passes; then its recorded controller inputs go through both cores (issue 14): the same
    enable, mode and faults on every tick, valve commands within the float32 bound (host_tools.dev.core_equiv)."""
    r = F.run_case(name, log_dir=str(tmp_path))
    assert r["passed"], r["detail"]
    _PY_REACTION[name] = (r["mode"], r["reaction_ms"])
    # 4x (not the lockstep runs' 2x) the binary32 inputs' own effect: after the fault, the field set's fast D2
    # observer (L2 = 200) amplifies the core's own float32 rounding more than the inputs' (tip_left_off: C vs
    # double 4.15e-4 V, inputs alone 1.73e-4, C vs the double core on the same binary32 inputs 3.6e-4); 8x since
    # every run arms through the test stroke (issue 23) and NRCDC starts from the boom it moved (-6.9 V at
    # ACTIVE entry): valve_spool_frozen_pe30_s1 C vs double 2.23e-3 V, inputs alone 3.05e-4, modes identical
    eq, bad = core_equiv.check(seamlog.read(str(tmp_path / "seam.bin")), wrap=name in WRAP, factor=8.0)
    assert not bad, bad
    case = F.CASES[name]
    assert r["mode"] == case.expect
    assert r["min_tip_m"] > 0.0
    if case.expect == "ACTIVE":
        assert r["reaction_ms"] is None
    else:
        assert 0.0 <= r["reaction_ms"] <= F.BUDGET_MS


@pytest.mark.parametrize("name", ["stroke_stuck", "press_a_off", "tips_both_off", "loop_stall_3x3ms",
                                  "stroke_polarity_flip", "valve_spool_frozen", "valve_hard_over_pe30_s1",
                                  "valve_spool_frozen_pe30_s2"])
def test_c_core_closed_loop_same_reaction(name):
    """A fault of each kind of reaction run closed loop on the C core: it passes with the Python core's mode
    and reaction time (the whole matrix: `make equiv`)."""
    py = _PY_REACTION.get(name)
    if py is None:  # run alone, or not in the matrix test (the pe30 seeds 2-3)
        r = F.run_case(name)
        py = (r["mode"], r["reaction_ms"])
    c = F.run_case(name, core="c")
    assert c["passed"], c["detail"]
    assert (c["mode"], c["reaction_ms"]) == py


def test_matrix_covers_the_issue():
    cases = F.CASES.values()
    assert len(F.CASES) >= 24
    for dev in ("ionode", "ultrasonic", "sbg", "valve", "bus", "app", "operator"):
        assert any(c.device == dev for c in cases), dev
    kinds = {c.fault for c in cases}
    for k in ("off", "stuck", "garbage", "wrong", "slow", "delayed", "intermittent", "E2E repeated",
              "E2E lost", "E2E wrong sequence", "E2E bad CRC", "E2E masquerade", "bus-off", "error frames",
              "send failure", "CRC burst", "byte loss", "NaN", "out of range", "overrun", "babbling node"):
        assert k in kinds, k
    assert {"DEGRADED", "SAFE", "ACTIVE"} <= {c.expect for c in cases}
    assert sum(c.reset for c in cases) >= 4
    ops = {c.name: c for c in cases if c.device == "operator"}  # issue 12 "Also": the cab terminal's frame
    assert {"off", "E2E repeated", "E2E bad CRC", "E2E masquerade", "arm while red", "reset while red"} <= {
        c.fault for c in ops.values()}
    assert all(c.expect == "STANDBY" for c in ops.values() if c.fault in ("off", "E2E repeated", "E2E masquerade"))
    # issue 12 "Also": a babbling node at full load keeps the loop ACTIVE (dropped and counted); starving
    # the legit frames (outbid, or beyond the receive budget) ends in SAFE
    babble = {c.name: c.expect for c in cases if c.fault == "babbling node"}
    assert babble == {"babbling_node": "ACTIVE", "babbling_node_over_budget": "SAFE",
                      "babbling_node_high_prio": "SAFE"}, babble


def test_a_wrong_expectation_fails():
    """The harness can fail: a benign fault declared SAFE, and a SAFE fault declared benign."""
    orig = F.CASES
    try:
        F.CASES = dict(orig)
        F.CASES["x_benign_as_safe"] = F.Case("x_benign_as_safe", "app", "overrun", "SAFE", F._stall(1000),
                                             F.at_injection, "one late tick declared critical", realtime=True)
        F.CASES["x_safe_as_benign"] = F.Case("x_safe_as_benign", "ionode", "off", "ACTIVE",
                                             F._knob("stroke", "off"), None, "stroke off declared benign")
        a = F.run_case("x_benign_as_safe")
        b = F.run_case("x_safe_as_benign")
    finally:
        F.CASES = orig
    assert not a["passed"] and "never reached" in a["detail"]
    assert not b["passed"] and "left ACTIVE" in b["detail"]


def test_the_joint_hold_check_fails_on_a_leaking_cylinder():
    """After SAFE has closed the valve, the matrix's promise is that the locked joint holds (faults module
    doc). The check can fail: the same hard-over runaway with the held cylinder's chambers leaking into each
    other (a failed piston seal: x 200 the set's lumped leakage while the ports are held) reaches SAFE as
    designed, but the closed valve no longer locks the boom, which sinks, and the case fails on the
    joint-hold check alone."""
    def leaking_hard_over(ctx):
        F._valve_drive("hard_over", 10.0)(ctx)
        pl = ctx.rig.side.plant
        pl.hold_leakage_m3_s_pa = 200.0 * pl.p["leakage_m3_s_pa"]
        pl.rebuild()  # the derivatives capture their parameters
    orig = F.CASES
    try:
        F.CASES = {**orig, "x_leak": F.Case("x_leak", "valve", "stuck", "SAFE", leaking_hard_over,
                                             F.motion_implausible, "hard over, then a leaking cylinder")}
        r = F.run_case("x_leak")
        ok = F.run_case("valve_hard_over")
    finally:
        F.CASES = orig
    assert ok["passed"], ok["detail"]
    # the joint-hold check runs only when every other check passed (SAFE in time, tips clear until closed)
    assert not r["passed"] and r["mode"] == "SAFE" and "does not hold the boom" in r["detail"], r["detail"]


def test_cli_json_contract(tmp_path, capsys):
    path = tmp_path / "faults.json"
    rc = F.main(argparse.Namespace(json=str(path), only="loop_stall_3ms,e2e_lost_once", jobs=2))
    assert rc == 0
    doc = json.loads(path.read_text())
    assert [c["name"] for c in doc["cases"]] == ["loop_stall_3ms", "e2e_lost_once"]
    for c in doc["cases"]:
        assert set(c) == {"name", "passed", "mode", "reaction_ms", "detail"}
    assert doc["cases"][0]["mode"] == "SAFE" and doc["cases"][1]["reaction_ms"] is None
    assert "loop_stall_3ms" in capsys.readouterr().out


def test_cli_rejects_unknown_case(capsys):
    assert F.main(argparse.Namespace(json=None, only="no_such_case", jobs=1)) == 2
    assert "no_such_case" in capsys.readouterr().err
