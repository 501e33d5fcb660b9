"""Supervisor: stale / NaN / range / stuck -> SAFE within budget, latching, reset only when green,
DEGRADED on one tip lost, gain check and invalid parameters refuse ACTIVE."""

import math

import pytest

from firmware.core import Core
from firmware.fmath import eig3sym, gain_check
from firmware.params import defaults
from firmware.records import Fault, Mode, RefuseReason, SampleStatus, TestStrokeResult


def feed(core, now, skip=(), u=0.0):
    inp = core.inputs
    dz = 1e-6 * ((now // 1000) % 7)  # real sensors are never bit-identical
    vals = {"stroke_m": 0.09 + dz, "p_a_pa": 3.5e6 + dz, "p_b_pa": 5.0e6 + dz, "tip_left_m": 0.8 + dz,
            "tip_right_m": 0.8 + dz, "imu_roll_rad": dz, "imu_rate_rad_s": dz, "valve_spool": u / 10.0}
    for name, v in vals.items():
        if name not in skip:
            getattr(inp, name).update(v, now)


def armed_core(law="nrcdc", **kw):
    p = defaults()
    p.update(kw)
    c = Core(p, law)
    c.set_reference("hold")
    for k in range(1, 30):
        feed(c, k * 1000)
        c.tick(k * 1000)
    assert c.mode == Mode.STANDBY
    c.waive_test_stroke()  # open loop: no plant answers a test stroke here (tests/test_safety_table.py runs it)
    assert c.arm(), c.arm_reason()
    c.tick(30_000)
    assert c.mode == Mode.ACTIVE
    return c


def run_until_safe(c, start_us, n, skip=(), mutate=None):
    for k in range(n):
        now = start_us + k * 1000
        feed(c, now, skip)
        if mutate:
            mutate(c, now)
        cmd = c.tick(now)
        if c.mode == Mode.SAFE:
            assert cmd.u_v == 0.0 and not cmd.enable
            return (now - start_us) / 1000.0
    return None


@pytest.mark.parametrize("signal, bit, budget_ms", [
    ("stroke_m", Fault.STROKE_STALE, 12), ("imu_roll_rad", Fault.IMU_STALE, 27),
    ("valve_spool", Fault.VALVE_STATUS_STALE, 32)])
def test_stale_critical_signal_goes_safe_within_budget(signal, bit, budget_ms):
    c = armed_core()
    t = run_until_safe(c, 31_000, 200, skip=(signal,))
    assert t is not None and t <= budget_ms
    assert c.sup.latched & bit


@pytest.mark.parametrize("status, bit", [(SampleStatus.OUT_OF_RANGE, Fault.RANGE),
                                         (SampleStatus.E2E_ERROR, Fault.E2E),
                                         (SampleStatus.DEVICE_ERROR, Fault.DEVICE)])
def test_bad_status_goes_safe_at_once(status, bit):
    c = armed_core()

    def bad(core, now):
        core.inputs.stroke_m.reject(status)
    t = run_until_safe(c, 31_000, 10, skip=("stroke_m",), mutate=bad)
    assert t is not None and t <= 1
    assert c.sup.latched & bit


def test_nan_in_computed_values_goes_safe():
    c = armed_core()

    def nan(core, now):
        core.inputs.p_a_pa.value = math.nan  # a HAL bug: NaN reaches x3 and the law
    t = run_until_safe(c, 31_000, 10, mutate=nan)
    assert t is not None and t <= 1
    assert c.sup.latched & Fault.NON_FINITE


def test_stuck_stroke_while_commanded_goes_safe_within_budget():
    c = armed_core()
    c.u_prev = 5.0  # valve commanded

    def freeze(core, now):
        core.inputs.stroke_m.update(0.0912, now)  # fresh frames, identical value
        core.u_prev = 5.0
    t = run_until_safe(c, 31_000, 200, skip=("stroke_m",), mutate=freeze)
    assert t is not None and t <= 35
    assert c.sup.latched & Fault.STUCK


def test_link_faults_go_safe():
    for attr, val, bit in (("bus_off", True, Fault.BUS_OFF), ("valve_fault", True, Fault.VALVE_FAULT)):
        c = armed_core()

        def f(core, now, attr=attr, val=val):
            setattr(core.inputs.link, attr, val)
        assert run_until_safe(c, 31_000, 5, mutate=f) is not None
        assert c.sup.latched & bit
    c = armed_core()

    def grow(core, now):
        core.inputs.link.serial_crc_errors += 1
    assert run_until_safe(c, 31_000, 50, mutate=grow) <= 10
    c = armed_core()
    c.note_overrun(3)
    assert run_until_safe(c, 31_000, 3) is not None
    assert c.sup.latched & Fault.OVERRUN


def test_safe_latches_and_reset_only_when_green():
    c = armed_core()
    t = run_until_safe(c, 31_000, 100, skip=("stroke_m",))
    assert t is not None
    now = 200_000
    c.tick(now)  # still stale
    assert not c.reset()
    assert c.mode == Mode.SAFE
    for _k in range(5):  # signal back: still latched (no automatic restart)
        now += 1000
        feed(c, now)
        c.tick(now)
    assert c.mode == Mode.SAFE
    assert not c.reset() and c.sup.refuse == RefuseReason.HEALING  # green for 5 ms, not heal_us
    heal = int(c.p["heal_us"])
    while now < 205_000 + heal:
        now += 1000
        feed(c, now)
        c.tick(now)
    assert c.reset()
    assert c.mode == Mode.TEST  # the reset's test stroke: a bounded pulse each way, enable on
    drove = False
    for _k in range(1000):
        now += 1000
        feed(c, now)
        cmd = c.tick(now)
        drove |= cmd.enable and abs(cmd.u_v) > 0.1
        if c.mode != Mode.TEST:
            break
    # open loop: nothing answers the pulse, so the test stroke fails and SAFE latches again with its cause
    assert drove and c.mode == Mode.SAFE and not c.command.enable
    assert c.telemetry.test_stroke == TestStrokeResult.NO_RESPONSE and c.sup.latched & Fault.TEST_STROKE


def test_one_tip_lost_degrades_and_recovers():
    c = armed_core()
    now = 31_000
    for _k in range(200):
        now += 1000
        feed(c, now, skip=("tip_left_m",))
        c.tick(now)
    assert c.mode == Mode.DEGRADED
    assert c.command.enable
    assert c.telemetry.faults & Fault.TIP_LEFT_STALE
    feed(c, now + 1000)
    c.tick(now + 1000)
    assert c.mode == Mode.ACTIVE


def test_pressures_lost_degrades_to_pressure_free_law():
    c = armed_core()
    now = 31_000
    for _k in range(40):
        now += 1000
        feed(c, now, skip=("p_a_pa",))
        c.tick(now)
    assert c.mode == Mode.DEGRADED


def test_both_tips_lost_when_following_terrain_goes_safe():
    c = armed_core()
    c.set_reference("terrain")
    t = run_until_safe(c, 31_000, 300, skip=("tip_left_m", "tip_right_m"))
    assert t is not None and t <= 152


def test_gain_check_paper_numbers():
    assert gain_check(100, 4, 2, 22.26, 0.22, 0.0, 0.5434) == pytest.approx(-39.4, abs=0.05)
    assert gain_check(100, 4, 41.4, 22.26, 0.22, 0.0, 0.5434) > 0  # paper form needs k3 >= 41.4
    assert gain_check(100, 4, 46.4, 12.13, 0.22, 0.0, 0.5434) < 0  # theta2n-corrected needs 46.5
    assert gain_check(100, 4, 46.5, 12.13, 0.22, 0.0, 0.5434) > 0
    assert eig3sym(2, -1, 0, 2, -1, 2) == pytest.approx((2 - math.sqrt(2), 2.0, 2 + math.sqrt(2)))


def test_gain_check_refuses_active_naming_the_eigenvalue():
    p = defaults()
    p.update(k1=100.0, k2=4.0, k3=2.0)
    c = Core(p, "nrcdc")
    for k in range(1, 30):
        feed(c, k * 1000)
        c.tick(k * 1000)
    assert not c.arm()
    assert "smallest eigenvalue -97.86" in c.arm_reason()
    assert c.telemetry.faults & Fault.GAIN_CHECK


def test_invalid_parameters_refuse_active():
    p = defaults()
    p["k1"] = -3.0
    c = Core(p, "nrcdc")
    assert c.param_error and "k1" in c.param_error
    for k in range(1, 30):
        feed(c, k * 1000)
        c.tick(k * 1000)
    assert not c.arm()
    assert "k1" in c.arm_reason()
    assert c.telemetry.faults & Fault.PARAMS_INVALID
    assert not c.command.enable


def test_linkage_geometry_is_cross_checked_at_load():
    """issue 12 item 4: stroke_at_l20_m = 0.5 passed the range check and a stroke of 0 gave g1 = 0."""
    from firmware.calibration import CalibrationError, dumps, parse
    from firmware.params import check
    from firmware.paramspec import ParamError

    for bad, text in (({"stroke_at_l20_m": 0.5}, "stroke_at_l20_m = 0.5"),
                      ({"l20_m": 1.15}, "does not close the linkage")):
        with pytest.raises(ParamError, match=text):
            check(bad)
        c = Core(bad, "nrcdc")
        assert text.split()[0] in c.param_error and not c.arm()
        good = dumps(defaults())
        key = next(iter(bad))
        with pytest.raises(CalibrationError, match=text):
            parse(good.replace(f"{key} = {defaults()[key]!r}", f"{key} = {bad[key]!r}"), "cal.toml")


def test_a_stroke_beyond_the_cylinder_goes_safe_and_never_divides_by_zero():
    for value in (0.0, -0.01, 0.19, 1.0):
        c = armed_core()

        def f(core, now, value=value):
            core.inputs.stroke_m.update(value, now)
        t = run_until_safe(c, 31_000, 20, skip=("stroke_m",), mutate=f) if value not in (0.0,) else None
        if value == 0.0:  # the fully retracted end is a valid reading: no exception, finite estimates
            for k in range(20):
                feed(c, 31_000 + k * 1000, skip=("stroke_m",))
                f(c, 31_000 + k * 1000)
                c.tick(31_000 + k * 1000)
            assert math.isfinite(c.est.zeta_dot) and c.est.g1 > 0.0
        else:
            assert t is not None and c.sup.latched & Fault.BOOM_LIMIT, value


def test_pressures_back_settle_in_degraded_with_the_observers_held_then_reprimed():
    """issue 12 item 7: no observer integration on frozen pressures; DEGRADED for press_settle_us after."""
    c = armed_core()
    now = 31_000
    for _k in range(200):  # pressures stale for 200 ms
        now += 1000
        feed(c, now, skip=("p_a_pa", "p_b_pa"))
        c.tick(now)
    assert c.mode == Mode.DEGRADED and c.sup.press_lost
    z = (c.obs.z0, c.obs.z1, c.obs.z3, c.obs.z4)
    now += 1000
    feed(c, now, skip=("p_a_pa", "p_b_pa"))
    c.tick(now)
    assert (c.obs.z0, c.obs.z1, c.obs.z3, c.obs.z4) == z  # held, not fed the frozen x3
    back = now + 1000
    settle = int(c.p["press_settle_us"])
    while now < back + settle + 5000:
        now += 1000
        feed(c, now)
        c.tick(now)
        if now == back:
            assert c.obs.z3 == c.est.x3 and c.obs.z1 == z[1]  # re-primed outputs, disturbances kept
        if now < back + settle - 1000:
            assert c.mode == Mode.DEGRADED, now - back
    assert c.mode == Mode.ACTIVE
