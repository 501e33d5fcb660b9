"""issue 23 item 1: the supervisor's mode logic is one table (firmware.supervisor.TRANSITIONS), the C core uses a
copy generated from it, docs/safety.md prints it; every row is exercised in both cores, and a critical fault
latches SAFE from every mode with the valve undriven and the watchdog unserviced."""

import os

import pytest

from firmware import ccore
from firmware import supervisor as S
from firmware.core import Core
from firmware.params import defaults
from firmware.records import Fault, Mode, RefuseReason, TestStrokeResult

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, "docs", "safety.md")


def test_docs_print_the_table_from_the_code():
    assert S.main(["--check", DOC]) == 0, "run python -m firmware.supervisor --write docs/safety.md"
    with open(DOC, encoding="utf-8") as fh:
        assert S.table_markdown() in fh.read()


def test_the_table_is_complete_and_c_uses_the_generated_copy():
    pairs = [(m, e) for m, e, _n, _a in S.TRANSITIONS]
    assert len(pairs) == len(set(pairs)) == S.N_MODES * S.N_EVENTS
    from firmware.c import gen_headers
    assert gen_headers.stale() == []
    # SAFE is left only by RESET (through TEST); every CRIT row outside SAFE latches SAFE
    for m, e, n, a in S.TRANSITIONS:
        if m == Mode.SAFE:
            assert n == (Mode.TEST if e == S.E_RESET else Mode.SAFE)
        elif e == S.E_CRIT:
            assert (n, a) == (Mode.SAFE, S.A_LATCH), Mode(m).name


@pytest.mark.parametrize("core", ["py", "c"])
def test_every_row(core):
    """Each (mode, event) row from its mode: the next mode and the refusal, and (Python) the action's effect."""
    c = Core(defaults()) if core == "py" else ccore.CCore(defaults())
    for m, e, n, a in S.TRANSITIONS:
        if core == "c":
            r = c._lib.ob_b_apply(c._ptr, m, e, 5000)
            assert (r & 0xFF, r >= 256) == (n, a == S.A_REFUSE), (Mode(m).name, S.EVENTS[e][0])
            continue
        sup = c.sup
        sup.mode = m
        sup.latched = 0
        sup.faults = int(Fault.STROKE_STALE)
        sup.enter_active = False
        sup.ts_result = TestStrokeResult.RUNNING if m == Mode.TEST else TestStrokeResult.NOT_RUN
        sup.ts_goal_active = False
        ok = sup.apply(e, 5000)
        assert sup.mode == n, (Mode(m).name, S.EVENTS[e][0])
        assert ok == (a != S.A_REFUSE)
        if a == S.A_REFUSE:
            assert sup.refuse == RefuseReason.NOT_IN_THIS_MODE
        if a == S.A_LATCH:
            assert sup.latched & Fault.STROKE_STALE and sup.trip_us == 5000
            if m == Mode.TEST:
                assert sup.latched & Fault.TEST_STROKE and sup.ts_result != TestStrokeResult.RUNNING
        if a == S.A_START_TEST:
            assert sup.ts_result == TestStrokeResult.RUNNING and sup.ts_goal_active == (e == S.E_ARM)
        if a in (S.A_ENTER_ACTIVE, S.A_PASS_ACTIVE):
            assert sup.enter_active
        if a == S.A_ARM_AFTER:
            assert sup.ts_goal_active
        if a in (S.A_PASS, S.A_PASS_ACTIVE):
            assert sup.latched == 0 and sup.test_ok and sup.ts_result == TestStrokeResult.PASSED


def feed(core, now, skip=()):
    inp = core.inputs
    dz = 1e-6 * ((now // 1000) % 7)
    vals = {"stroke_m": 0.09 + dz, "p_a_pa": 3.5e6 + dz, "p_b_pa": 5.0e6 + dz, "tip_left_m": 0.8 + dz,
            "tip_right_m": 0.8 + dz, "imu_roll_rad": dz, "imu_rate_rad_s": dz,
            "valve_spool": core.command.u_v / 10.0 if core.command.enable else 0.0}
    for name, v in vals.items():
        if name not in skip:
            getattr(inp, name).update(v, now)


def _undriven(c):
    return c.command.u_v == 0.0 and not c.command.enable and not c.watchdog_ok()


@pytest.mark.parametrize("core", ["py", "c"])
def test_a_critical_fault_latches_safe_from_init_standby_and_test(core):
    mk = (lambda: Core(defaults())) if core == "py" else (lambda: ccore.CCore(defaults()))
    # INIT: the valve status never came (WAIT), then the bus goes off -> SAFE, not STANDBY
    c = mk()
    for k in range(1, 20):
        feed(c, k * 1000, skip=("valve_spool",))
        c.tick(k * 1000)
    assert c.mode == Mode.INIT
    c.inputs.link.bus_off = True
    c.tick(20_000)
    assert c.mode == Mode.SAFE and c.sup.latched & Fault.BUS_OFF and _undriven(c)
    # STANDBY: the stroke goes stale -> SAFE (it used to stay STANDBY, and the watchdog ran on)
    c = mk()
    for k in range(1, 30):
        feed(c, k * 1000)
        c.tick(k * 1000)
    assert c.mode == Mode.STANDBY and c.watchdog_ok()
    now = 30_000
    while c.mode == Mode.STANDBY and now < 100_000:
        now += 1000
        feed(c, now, skip=("stroke_m",))
        c.tick(now)
    assert c.mode == Mode.SAFE and c.sup.latched & Fault.STROKE_STALE and _undriven(c)
    for _k in range(50):  # the stroke is back: still SAFE, undriven, no watchdog service
        now += 1000
        feed(c, now)
        c.tick(now)
        assert c.mode == Mode.SAFE and _undriven(c)
    assert not c.reset() and c.sup.refuse == RefuseReason.HEALING
    while now < 400_000:
        now += 1000
        feed(c, now)
        c.tick(now)
    assert c.reset() and c.mode == Mode.TEST and c.watchdog_ok()  # the service resumes only for the test stroke
    # TEST: a fault during the stroke -> SAFE, the stroke's verdict ABORTED
    for _k in range(60):
        now += 1000
        feed(c, now)
        c.tick(now)
    assert c.mode == Mode.TEST and c.command.enable
    c.inputs.link.valve_fault = True
    now += 1000
    feed(c, now)
    c.tick(now)
    assert c.mode == Mode.SAFE and _undriven(c)
    assert c.telemetry.test_stroke == TestStrokeResult.ABORTED and c.sup.latched & Fault.TEST_STROKE


@pytest.mark.parametrize("core", ["py", "c"])
def test_reset_limit_and_machine_identity(core):
    c = Core(defaults()) if core == "py" else ccore.CCore(defaults())
    c.set_machine(0x1234)
    for k in range(1, 30):
        feed(c, k * 1000)
        c.tick(k * 1000)
    assert not c.arm() and c.sup.refuse == RefuseReason.MACHINE_MISMATCH  # the node never reported
    assert "MACHINE_MISMATCH" in c.arm_reason() or "machine_id" in c.arm_reason()
    c.inputs.link.machine_id = 0x9999  # another machine's I/O node
    feed(c, 30_000)
    c.tick(30_000)
    assert not c.arm() and c.sup.refuse == RefuseReason.MACHINE_MISMATCH
    c.inputs.link.machine_id = 0x1234
    feed(c, 31_000)
    c.tick(31_000)
    assert c.arm() and c.mode == Mode.TEST
    # reset_max: open loop the test stroke fails each time; after reset_max resets a power cycle is needed
    now = 31_000
    resets = 0
    for _round in range(int(defaults()["reset_max"]) + 1):
        while c.mode != Mode.SAFE and now < 10_000_000:
            now += 1000
            feed(c, now)
            c.tick(now)
        for _k in range(200):
            now += 1000
            feed(c, now)
            c.tick(now)
        if c.reset():
            resets += 1
        else:
            break
    assert resets == int(defaults()["reset_max"]) and c.sup.refuse == RefuseReason.RESET_LIMIT


@pytest.mark.parametrize("core", ["py", "c"])
def test_a_calibration_change_makes_the_next_arm_run_the_test_stroke(core):
    c = Core(defaults()) if core == "py" else ccore.CCore(defaults())
    for k in range(1, 30):
        feed(c, k * 1000)
        c.tick(k * 1000)
    c.waive_test_stroke()  # as if one had passed
    assert c.arm() and c.mode == Mode.ACTIVE
    c.disarm()
    c.tick(30_000)
    assert c.mode == Mode.STANDBY
    assert c.set_params(dict(defaults(), k2=4.5))  # a calibration change
    feed(c, 31_000)
    c.tick(31_000)
    assert c.arm() and c.mode == Mode.TEST
