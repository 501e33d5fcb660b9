"""issue 23 items 1-2 through the lockstep SIL (real drivers, the cab terminal on the bus): latent faults at
power-up end the first ARM in SAFE with the test stroke's cause while the true tips stay above tip_min_m; a
RESET with the fault still there is refused or fails its test stroke."""

import math

import pytest

from firmware.records import Fault, Mode, RefuseReason, TestStrokeResult
from sim_target import lockstep as L
from sim_target.params import TIP_MIN_M


def _flip_stroke(rig):
    from host_tools.sim.fault_kit import Mirrored
    sens = rig.side.sensors
    sens.stroke = Mirrored(sens.stroke, 2.0 * rig.side.plant.stroke_m, 0.0)


def _drive(kind, volts=0.0):
    def inject(rig):
        v = rig.side.valve
        v.drive_fault = kind
        v.drive_fault_v = volts
    return inject


LATENT = {  # fault present from power-up -> the test stroke verdict (or the monitor) that must end it
    "valve_gain_inverted": (_drive("inverted"), {TestStrokeResult.INVERTED_GAIN}),
    "stroke_polarity_inverted": (_flip_stroke, {TestStrokeResult.INVERTED_STROKE}),
    "valve_spool_frozen": (_drive("frozen", 0.0), {TestStrokeResult.NO_RESPONSE}),
    "valve_hard_over": (_drive("hard_over", 10.0), {TestStrokeResult.HARD_OVER, TestStrokeResult.NOT_RUN}),
}


def _run(plant, inject, core="py", steps=1500, after=None):
    cfg = L.RunConfig("field", "nrcdc", duration_s=steps / 1000, plant_file=plant, core=core)
    out = {"modes": [], "min_tip": math.inf}
    with L.Rig(cfg) as rig:
        inject(rig)
        prev = None
        for k in range(steps):
            rig.step()
            m = rig.core.mode
            if m != prev:
                out["modes"].append(m)
                prev = m
            # while the valve may drive: not once SAFE has closed it (the locked boom then follows the chassis,
            # item 7's lift request)
            if k > 50 and not (m == Mode.SAFE and abs(rig.side.plant.spool) < 0.05):
                p = rig.side.plant
                out["min_tip"] = min(out["min_tip"], p.tip_left_height_m, p.tip_right_height_m)
            if after is not None:
                after(rig, k)
        out["ts"] = TestStrokeResult(rig.core.telemetry.test_stroke)
        out["latched"] = rig.core.sup.latched
        out["mode"] = rig.core.mode
    return out


@pytest.mark.sil
@pytest.mark.parametrize("plant", ["field", "field24"])
@pytest.mark.parametrize("name", sorted(LATENT))
def test_first_arm_with_a_latent_fault_ends_in_safe_with_its_cause(name, plant):
    inject, causes = LATENT[name]
    r = _run(plant, inject, steps=1200)
    assert r["mode"] == Mode.SAFE, r
    assert Mode.ACTIVE not in r["modes"], r["modes"]
    if r["ts"] != TestStrokeResult.NOT_RUN:
        assert r["latched"] & Fault.TEST_STROKE
    assert r["min_tip"] > TIP_MIN_M, r["min_tip"]
    if (name, plant) == ("valve_gain_inverted", "field24") and r["ts"] not in causes:
        # known defect: SAFE and TEST_STROKE hold (checked above), but the cause is named INVERTED_STROKE:
        # x3 is still settling from start-up when the first pulse begins and its drift reads as the pressures
        # answering the command (fix: the settle phase also waits for x3 to be still, both cores)
        pytest.xfail(f"cause named {r['ts'].name}, not INVERTED_GAIN (x3 still settling at the first pulse)")
    assert r["ts"] in causes, (r["ts"], Fault(r["latched"]))


@pytest.mark.sil
@pytest.mark.parametrize("core", ["py", "c"])
def test_a_calibration_for_another_machine_never_leaves_standby(core):
    """The calibration is bound to the plant's [machine] identity; the I/O node reports another machine
    (the node emulator's NODE_INFO): ARM is refused with MACHINE_MISMATCH and says why."""
    from sim_target.params import load_plant
    cfg = L.RunConfig("field", "nrcdc", duration_s=0.8, core=core, bind_machine=True)
    with L.Rig(cfg) as rig:
        rig.side.ionode.machine_id = load_plant("field24").machine_id  # a node moved from another machine
        for _k in range(800):
            rig.step()
        assert rig.core.mode == Mode.STANDBY and rig.arm_refusals > 0
        assert rig.core.telemetry.refuse_reason == RefuseReason.MACHINE_MISMATCH
        assert not rig.core.command.enable
        rig.side.ionode.machine_id = rig.side.ps.machine_id  # the right machine: arms (test stroke first)
        for _k in range(1200):
            rig.step()
        assert rig.core.mode == Mode.ACTIVE


@pytest.mark.sil
@pytest.mark.parametrize("core", ["py", "c"])
def test_a_transport_delay_limit_cycle_trips_instability_within_two_periods(core):
    """30 ms of extra stroke latency from t = 2 s: NRCDC goes into a rail-to-rail limit cycle (period ~0.24 s);
    INSTABILITY latches SAFE within two of its periods of the first rail-to-rail swing (MOTION took 2.7 s)."""
    from sim_target.faults import FaultKnob
    cfg = L.RunConfig("field", "nrcdc", duration_s=3.5, core=core,
                      faults={"stroke": FaultKnob("delayed", 2.0, magnitude=0.03)})
    first_rail = None
    with L.Rig(cfg) as rig:
        for k in range(3500):
            rig.step()
            c = rig.core
            if k > 2000 and first_rail is None and abs(c.command.u_v) >= 9.0:
                first_rail = k
            if c.mode == Mode.SAFE:
                break
        assert c.mode == Mode.SAFE and c.sup.latched & Fault.INSTABILITY, Fault(c.sup.latched)
        assert first_rail is not None and k - first_rail <= 2 * 240, (first_rail, k)


@pytest.mark.sil
def test_sustained_lateness_is_a_fault_of_its_own():
    """App.run_realtime on a simulated clock: one tick in eight starts 0.7 ms late (never a whole period, so
    no overrun): INSTABILITY; the same lateness once in 100 ticks is benign."""
    for every, expect in ((8, True), (100, False)):
        cfg = L.RunConfig("field", "nrcdc", duration_s=2.5)
        with L.Rig(cfg) as rig:
            for t in range(1_000_000, 2_500_000, every * 1000):
                rig.clock.stall_at(t, 700)
            rig.run_realtime(2.4)
            c = rig.core
            assert rig.app.stats.overruns == 0
            tripped = bool(c.sup.latched & Fault.INSTABILITY)
            assert tripped == expect, (every, c.mode, Fault(c.sup.latched))
            if not expect:
                assert c.mode == Mode.ACTIVE


@pytest.mark.sil
@pytest.mark.parametrize("plant", ["field", "field24"])
def test_a_reset_with_the_runaway_still_there_is_refused_or_fails_its_test_stroke(plant):
    """The valve goes hard over while ACTIVE: SAFE, the watchdog cuts its power, the monitors go green at u = 0
    (the issue's attack). A RESET press at once is refused (FAULT_PRESENT / HEALING); one after the healing time
    is accepted, the test stroke re-powers the valve, finds it HARD_OVER and latches SAFE again; the true tips
    stay above tip_min_m until the valve closed each time."""
    st = {"safe": 0, "pressed": [], "refused": [], "modes": []}

    def after(rig, k):
        c = rig.core
        if k == 2000:
            v = rig.side.valve
            v.drive_fault, v.drive_fault_v = "hard_over", 10.0
        if c.mode == Mode.SAFE and st["safe"] == 0:
            st["safe"] = k
        if st["safe"] and k in (st["safe"] + 20, st["safe"] + 700):
            rig.ops.reset()
            st["pressed"].append(k)
        if st["pressed"] and k == st["pressed"][-1] + 2:
            st["refused"].append((c.mode, RefuseReason(c.telemetry.refuse_reason)))
        p = rig.side.plant
        tip = min(p.tip_left_height_m, p.tip_right_height_m)
        if c.mode == Mode.TEST and st["modes"][-1] != Mode.TEST:  # the accepted RESET's stroke starts
            st["ts_start"] = (tip, (tip - st["tip_prev"]) * 1000.0)  # the true lower tip, its rate (m/s)
        st["tip_prev"] = tip
        if not st["modes"] or st["modes"][-1] != c.mode:
            st["modes"].append(c.mode)
    r = _run(plant, lambda rig: None, steps=3800, after=after)
    assert st["refused"][0][0] == Mode.SAFE
    assert st["refused"][0][1] in (RefuseReason.FAULT_PRESENT, RefuseReason.HEALING), st
    assert r["mode"] == Mode.SAFE and Mode.ACTIVE not in st["modes"][st["modes"].index(Mode.SAFE):]
    if st["refused"][1][0] == Mode.SAFE:  # field24: the locked boom's tip is below tip_min_m (BOOM_LIMIT red)
        assert st["refused"][1][1] == RefuseReason.FAULT_PRESENT, st
    else:  # accepted: the test stroke re-powers the valve and finds it hard over
        assert st["modes"][-3:] == [Mode.SAFE, Mode.TEST, Mode.SAFE], st["modes"]
        assert r["ts"] == TestStrokeResult.HARD_OVER and r["latched"] & Fault.TEST_STROKE
        tip0, rate0 = st["ts_start"]
        if r["min_tip"] <= TIP_MIN_M and tip0 + 0.5 * rate0 < TIP_MIN_M:
            # known defect (P_TSDIP, host_tools/sim/fault_cases.py): the RESET is accepted while the locked boom
            # falls with the chassis toward tip_min_m (field24: 0.29 m, -0.49 m/s: there within the stroke's
            # 0.5 s at u = 0); the stroke's travel cap is the clearance at its start, not its trend, and the
            # re-powered hard-over valve adds its drop before HARD_OVER closes it (min tip 0.15 m)
            pytest.xfail(f"test stroke started with the tip at {tip0:.3f} m falling {rate0:.2f} m/s: min tip "
                         f"{r['min_tip']:.3f} m (P_TSDIP)")
    assert r["min_tip"] > TIP_MIN_M, r["min_tip"]
