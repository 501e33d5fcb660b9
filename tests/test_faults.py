"""The fault-injection matrix (host_tools.sim.faults): a subset of its cases, one test each, plus the
harness's own checks. The whole matrix runs on every shipped machine with both cores in `make faults-all`.

Each case is a closed-loop lockstep SIL run (field scenario, NRCDC) through the real drivers with the fault
injected on the real data path; ``run_case`` asserts no escaped exception, a finite and bounded valve
command and no VALVE_CMD on the bus driving the valve outside ACTIVE/DEGRADED, the designed mode within 50
ms of the fault becoming detectable, the true tips above tip_min_m from the injection to at least 8 s after
SAFE (the main lift raising the boom), every latched fault sent as a DTC and SAFE left only by an explicit
reset (refused while the fault is present, for the reset subset). Every tested case's recorded controller
inputs then go through the Python and the C core (issue 14).
"""

from __future__ import annotations

import argparse
import json

import pytest

from firmware import seamlog
from host_tools.dev import core_equiv
from host_tools.sim import faults as F
from host_tools.sim.fault_kit import _both, _hold_leak, _no_lift

pytestmark = pytest.mark.sil


@pytest.fixture(scope="module", autouse=True)
def _resource_tracker():
    """multiprocessing's resource tracker lives as long as this process: start it before the leak check."""
    from multiprocessing import resource_tracker
    resource_tracker.ensure_running()


# one case of each class and reaction (the whole matrix: `make faults-all`, `make equiv`): critical stale,
# frozen, wrong, runaway (+/-30 % model), degrading, benign, E2E, operator, bus, babbling node, loop, exception,
# and the sequences and starting modes that pass on main
TESTED = ["stroke_off", "stroke_polarity_flip", "press_a_off", "tips_both_off", "imu_slow", "valve_hard_over",
          "valve_spool_frozen_pe30_s2", "operator_lost", "operator_arm_while_red", "can_send_fail",
          "loop_stall_500ms", "stroke_off_from_degraded", "valve_status_off_in_safe",
          "valve_gain_inverted_reset_while_present",
          "imu_off_reset_while_present", "replay_arm_in_safe", "hold_leak_on_slope"]


# the clock-shifted replay (the run starts 5 s before the uint32 clock wraps: the wrap falls at 5 s, inside
# the reaction) for a fault of each kind: critical latched, degrading, the motion monitor
WRAP = ("stroke_off", "press_a_off", "stroke_polarity_flip")


# the Python core's closed-loop reactions by case, kept for test_c_core_closed_loop_same_reaction (this module is
# one xdist group, tests/conftest.py; a run logs nothing into its result, so the logged run is the same run)
_PY_REACTION: dict[str, tuple] = {}


@pytest.mark.parametrize("name", TESTED)
def test_fault_case(name, tmp_path):
    """The case passes; then its recorded controller inputs go through both cores (issue 14): the same
    enable, mode and faults on every tick, valve commands within the float32 bound (host_tools.dev.core_equiv)."""
    r = F.run_case(name, log_dir=str(tmp_path))
    assert r["passed"], r["detail"]
    _PY_REACTION[name] = (r["mode"], r["reaction_ms"], r["lift_raised_m"])
    # 4x (not the lockstep runs' 2x) the binary32 inputs' own effect: after the fault, the field set's fast D2
    # observer (L2 = 200) amplifies the core's own float32 rounding more than the inputs' (tip_left_off: C vs
    # double 4.15e-4 V, inputs alone 1.73e-4, C vs the double core on the same binary32 inputs 3.6e-4); 8x since
    # every run arms through the test stroke (issue 23) and NRCDC starts from the boom it moved (-6.9 V at
    # ACTIVE entry): valve_spool_frozen_pe30_s1 C vs double 2.23e-3 V, inputs alone 3.05e-4, modes identical
    # (tips_both_off, 11 s ACTIVE on the field set, drifted to 1.73e-2 V while the implicit FTDO carried z0, z3
    # rather than their errors: 6.9e-4 V since, host_tools/dev/state_equiv.py)
    eq, bad = core_equiv.check(seamlog.read(str(tmp_path / "seam.bin")), wrap=name in WRAP, factor=8.0)
    assert not bad, bad
    case = F.CASES[name]
    assert r["mode"] == case.expect
    assert r["min_tip_m"] > 0.0
    if r["post_safe_s"] is not None:  # the valve blocked: judged 8 s on, the lift raised the boom
        assert r["post_safe_s"] >= F.POST_SAFE_S and r["min_tip_after_safe_m"] >= F.FIELD_TIP_MIN_M
    if case.expect == "ACTIVE" or case.expect == case.start or case.expect == "BLOCKED" or (
            case.start == "DISARMED" and case.expect == "STANDBY"):
        assert r["reaction_ms"] is None
    else:
        assert 0.0 <= r["reaction_ms"] <= F.BUDGET_MS


@pytest.mark.parametrize("name", ["press_a_off", "loop_stall_500ms", "valve_spool_frozen_pe30_s2"])
def test_c_core_closed_loop_same_reaction(name):
    """A fault of each kind of reaction run closed loop on the C core: it passes with the Python core's mode
    and reaction time (the whole matrix: `make equiv`)."""
    py = _PY_REACTION.get(name)
    if py is None:  # run alone, or not in the matrix test (the pe30 seeds 2-3)
        r = F.run_case(name)
        py = (r["mode"], r["reaction_ms"], r["lift_raised_m"])
    c = F.run_case(name, core="c")
    assert c["passed"], c["detail"]
    assert (c["mode"], c["reaction_ms"]) == py[:2]
    # the same safe action: the same lift travel (within a 20 ms LIFT_REQ frame's worth, 4 mm)
    assert c["lift_raised_m"] == pytest.approx(py[2], abs=0.0045)


def test_matrix_covers_the_issue():
    cases = F.CASES.values()
    assert len(F.CASES) >= 24
    # issue 23 item 11: >= 90 judged cases; every mode as the starting state; the sequences' classes; a
    # pending case names what it waits for
    assert sum(not c.pending for c in cases) >= 90
    assert {"ACTIVE", "STANDBY", "INIT", "DEGRADED", "SAFE", "DISARMED"} <= {c.start for c in cases}
    for k in ("second node", "replay", "slow lie", "channel stuck", "channel scale", "channel drift", "gain"):
        assert k in {c.fault for c in cases}, k
    names = set(F.CASES)
    assert {"cal_edges_hard_over", "hold_leak_on_slope", "valve_gain_inverted_at_first_arm",
            "valve_hard_over_reset_while_present", "stroke_delay_30ms", "late_ticks_sustained"} <= names
    assert all(len(c.pending) > 20 for c in cases if c.pending)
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


def test_the_post_safe_window_fails_when_the_boom_sinks():
    """After SAFE the tips are judged for 8 s (issue 23 item 7). The check can fail: the hard-over runaway
    with the held cylinder's seal failed (200x the lumped leakage) on a machine whose main lift does not
    answer reaches SAFE as designed, but the blocked joint sinks and nothing raises the boom: the case fails
    on the tips alone, in the window after SAFE (the same case with the lift: hold_leak_on_slope passes)."""
    orig = F.CASES
    hv = orig["valve_hard_over"]
    try:
        F.CASES = {**orig, "x_sink": F.Case("x_sink", "valve", "stuck", "SAFE",
                                             _no_lift(_both(hv.inject, _hold_leak(200.0))), F.motion_implausible,
                                             "hard over, a failed seal, no lift")}
        r = F.run_case("x_sink")
    finally:
        F.CASES = orig
    assert not r["passed"] and r["mode"] == "SAFE" and "after SAFE" in r["detail"], r["detail"]
    assert r["reaction_ms"] is None and r["min_tip_after_safe_m"] < F.FIELD_TIP_MIN_M


def test_a_pending_case_is_reported_apart(tmp_path, capsys):
    """A case whose detection is not on main runs and is listed as pending, failing or not, and does not
    fail the matrix; the JSON says so with the reason."""
    orig = F.CASES
    try:
        F.CASES = {**orig, "x_pending": F.Case("x_pending", "ionode", "off", "ACTIVE", F._knob("stroke", "off"),
                                                None, "stroke off declared benign", pending="a detection to come")}
        path = tmp_path / "faults.json"
        rc = F.main(argparse.Namespace(json=str(path), only="x_pending", jobs=1))
    finally:
        F.CASES = orig
    doc = json.loads(path.read_text())
    c = doc["cases"][0]
    assert rc == 0 and c["pending"] is True and c["pending_reason"] == "a detection to come" and not c["passed"]
    out = capsys.readouterr().out
    assert "1 pending, 0 of them pass already" in out and "PENDING x_pending" in out


def test_cli_json_contract(tmp_path, capsys):
    path = tmp_path / "faults.json"
    rc = F.main(argparse.Namespace(json=str(path), only="loop_stall_3ms,e2e_lost_once", jobs=1))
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


def test_the_bus_check_sees_a_valve_cmd_the_core_did_not_make():
    """The judge reads the frames the controller put on the bus, not the core's output: a valve driver that
    encodes +2 V with the enable once the core is not ACTIVE (a HAL defect: the core's command stays
    neutral) fails the case at the first such frame."""
    from firmware.records import ValveCommand

    def bad_driver(ctx):
        F._knob("stroke", "off")(ctx)
        drv, core = ctx.rig.hal.valve, ctx.rig.core
        good, wrong = drv.encode_command, ValveCommand()
        wrong.u_v, wrong.enable = 2.0, True
        drv.encode_command = lambda cmd: good(cmd if core.mode == F.Mode.ACTIVE else wrong)
    orig = F.CASES
    try:
        F.CASES = {**orig, "x_hal": F.Case("x_hal", "ionode", "off", "SAFE", bad_driver, F.stale("stroke_m"),
                                            "stroke off, the valve driver drives the valve in SAFE")}
        r = F.run_case("x_hal")
    finally:
        F.CASES = orig
    assert not r["passed"] and "SAFE but VALVE_CMD on the bus with setpoint 2.0 V" in r["detail"], r["detail"]


def test_faults_all_writes_each_machine_and_core_and_the_doc_block(tmp_path):
    """`make faults-all` (host_tools.sim.faults_all): one pool over machines x cores, a JSON and a table per
    machine and core, the summary; host_tools.sim.faults_doc makes docs/safety.md's block from those files
    (a stale block fails --check)."""
    from host_tools.sim import faults_all, faults_doc
    rc = faults_all.main(["--plants", "lab", "--cores", "py,c", "--only", "imu_slow", "--out", str(tmp_path),
                          "--jobs", "1", "-q"])
    assert rc == 0
    doc = json.loads((tmp_path / "faults_all.json").read_text())
    for mc in ("lab/py", "lab/c"):
        s = doc["machines"][mc]
        assert (s["run"], s["judged"], s["passed"], s["failed"]) == (1, 1, 1, [])
        assert s["cpu_s"] > 0.0  # the case ran
    rec = json.loads((tmp_path / "faults_lab_c.json").read_text())["cases"]
    assert [r["name"] for r in rec] == ["imu_slow"] and rec[0]["passed"]
    md = tmp_path / "safety.md"
    md.write_text(f"x\n{faults_doc.BEGIN}\nold\n{faults_doc.END}\ny\n")
    assert faults_doc.main(["--dir", str(tmp_path), "--check", str(md)]) == 1
    assert faults_doc.main(["--dir", str(tmp_path), "--write", str(md)]) == 0
    text = md.read_text()
    assert "| lab / py | 1 | 1 | 1 | 0 | - |" in text and "| sbg | slow | ACTIVE | 2 (2) |" in text
    assert faults_doc.main(["--dir", str(tmp_path), "--check", str(md)]) == 0
    assert faults_all.cost_s("stroke_off") > faults_all.cost_s("imu_slow")  # longest first: SAFE runs 8 s on
