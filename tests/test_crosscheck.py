"""Issue 23 items 8, 9: the cross-checks (docs/safety.md 4.9), both cores, on synthetic samples through the tick.

The IMU cross-check: the EKF roll's change against the integrated gyro; quiet while both see the same swing,
CROSSCHECK (critical: SAFE) on a frozen roll, a frozen gyro, a scale error, a gyro bias, a roll drift. The tip
cross-check: each tip's ground height relative to the joint; quiet on heave (both tips together) and on a ground
slope (opposite), CROSSCHECK on a lie of one sensor, naming the side; critical only while following the terrain.
"""

from __future__ import annotations

import math

import pytest

from firmware import ccore
from firmware.core import Core
from firmware.params import defaults
from firmware.records import Fault, Mode, RefuseReason

A_RAD, W_RAD_S = 0.03, 2.0 * math.pi * 0.25  # the pendulum's swing: 1.7 deg at 0.25 Hz (0.047 rad/s: below the
# rate plausibility's 0.06 rad/s, so the cross-check is what finds a frozen or scaled channel)
HALF_SPAN_M = defaults()["half_span_m"]


def _core(kind: str, **over):
    p = {**defaults(), **over}
    return Core(p) if kind == "py" else ccore.CCore(p)


def _feed(c, now_us: int, roll: float, rate: float, tip_l: float, tip_r: float) -> None:
    inp = c.inputs
    dz = 1e-6 * ((now_us // 1000) % 7)  # real sensors are never bit-identical
    for name, v in (("stroke_m", 0.09 + dz), ("p_a_pa", 3.5e6 + dz), ("p_b_pa", 5.0e6 + dz), ("tip_left_m", tip_l),
                    ("tip_right_m", tip_r), ("imu_roll_rad", roll), ("imu_rate_rad_s", rate), ("valve_spool", 0.0)):
        getattr(inp, name).update(v, now_us)


def _run(c, t0_s: float, t1_s: float, imu=None, tips=None, stop: bool = True) -> float | None:
    """Tick from t0 to t1; the pendulum swings (roll, rate), the tips see it at HALF_SPAN_M (a level ground
    0.8 m down); ``imu(t, roll, rate)`` and ``tips(t, hl, hr)`` make the faults. Returns the first time
    CROSSCHECK is red, or None."""
    for k in range(int(round(t0_s * 1000)), int(round(t1_s * 1000))):
        now = k * 1000
        t = k * 1e-3
        roll = -A_RAD * math.cos(W_RAD_S * t)  # at rest at t = 0 (the rate plausibility's filters start there)
        rate = A_RAD * W_RAD_S * math.sin(W_RAD_S * t)
        sb = HALF_SPAN_M * math.sin(roll)  # the joint is still: the boom rolls with the pendulum
        hl, hr = 0.8 - sb, 0.8 + sb  # beta > 0: the right tip up (estimation.py ground_angle)
        if imu is not None:
            roll, rate = imu(t, roll, rate)
        if tips is not None:
            hl, hr = tips(t, hl, hr)
        _feed(c, now, roll, rate, hl, hr)
        c.tick(now)
        if c.sup.faults & Fault.CROSSCHECK and stop:
            return t
    return None


def _frozen(idx: int):
    held = {}

    def f(t, roll, rate):
        v = [roll, rate]
        held.setdefault("v", v[idx])
        v[idx] = held["v"]
        return v[0], v[1]
    return f


IMU_FAULTS = {  # the fault, and the time (s) by which the cross-check must name it
    "roll_frozen": (_frozen(0), 1.0),
    "rate_frozen": (_frozen(1), 1.0),
    "rate_x0.5": (lambda t, r, w: (r, 0.5 * w), 1.5),
    "rate_x1.5": (lambda t, r, w: (r, 1.5 * w), 1.5),
    "rate_bias_+5mrad/s": (lambda t, r, w: (r, w + 0.005), 7.0),
    "rate_bias_-5mrad/s": (lambda t, r, w: (r, w - 0.005), 7.0),
    "roll_drift_5mrad/s": (lambda t, r, w: (r + 0.005 * t, w), 7.0),
}


@pytest.mark.parametrize("core", ["py", "c"])
@pytest.mark.parametrize("fault", list(IMU_FAULTS))
def test_imu_channel_fault_is_a_crosscheck_and_latches_safe(core, fault):
    c = _core(core)
    assert _run(c, 0.001, 2.0) is None  # both channels agree: quiet
    assert c.mode == Mode.STANDBY
    fn, within_s = IMU_FAULTS[fault]
    t0 = 2.0
    t = _run(c, t0, t0 + within_s, imu=lambda t, r, w: fn(t - t0, r, w))
    assert t is not None, f"{fault} not seen within {within_s} s (peak residual {c.sup.peak_xi:.4f} rad)"
    c.tick(int(round(t * 1000)) * 1000 + 1000)
    assert c.mode == Mode.SAFE and c.sup.latched & Fault.CROSSCHECK  # critical in STANDBY too
    assert not c.sup.latched & (Fault.STUCK | Fault.PLAUSIBILITY_RATE | Fault.IMU_STALE)  # this monitor found it


@pytest.mark.parametrize("core", ["py", "c"])
def test_a_gyro_bias_the_tracker_follows_is_not_a_fault(core):
    # an uncalibrated Ellipse (0.1 deg/s, 1.75 mrad/s) from power-up: the bias tracker (gyro_bias_tau_s 20 s)
    # absorbs it while the residual peaks at about b tau_b tau / (tau_b + tau) ... below the bound
    c = _core(core)
    assert _run(c, 0.001, 8.0, imu=lambda t, r, w: (r, w + 0.00175)) is None  # its residual peaks near 9 s
    assert 0.003 < c.sup.peak_xi < 0.007


def _lie(side: str, rate_m_s: float, t0: float):
    def f(t, hl, hr):
        e = rate_m_s * max(0.0, t - t0)
        return (hl + e, hr) if side == "left" else (hl, hr + e)
    return f


@pytest.mark.parametrize("core", ["py", "c"])
@pytest.mark.parametrize("side, rate", [("left", 0.25), ("right", -0.25)])
def test_a_lie_of_one_tip_is_a_crosscheck_naming_it(core, side, rate):
    c = _core(core)
    c.set_reference("terrain")
    # terrain first: heave (both tips together, +/-0.05 m: the paddy's) and a ground slope (opposite, +/-0.3 m):
    # quiet, however the memory was primed (1.5 s after the first good tips)
    def terrain(t, hl, hr):
        h = 0.05 * math.sin(2.0 * math.pi * 0.2 * t)
        g = 0.3 * math.sin(2.0 * math.pi * 0.07 * t)
        return hl + h + g, hr + h - g
    assert _run(c, 0.001, 4.0, tips=terrain) is None
    assert c.sup.peak_xt_lie < 0.3
    lie = _lie(side, rate, 4.0)
    t = _run(c, 4.0, 8.0, tips=lambda t, hl, hr: lie(t, *terrain(t, hl, hr)))  # the same terrain goes on
    # the lie reaches tol 0.3 m at 1.2 s; the 0.2 s low-pass and the terrain add some
    assert t is not None and t - 4.0 < 2.0, (t, c.sup.peak_xt_lie)
    assert c.sup.xt_side == (-1 if side == "left" else 1)
    # critical while the tips steer: STANDBY refuses ARM with the fault named (no latch: the valve is not driven)
    assert c.mode == Mode.STANDBY and not c.arm() and c.sup.refuse == RefuseReason.FAULT_PRESENT


@pytest.mark.parametrize("core", ["py", "c"])
def test_tip_crosscheck_is_degrading_without_terrain_following(core):
    c = _core(core)
    c.set_reference("hold")
    t = _run(c, 0.001, 4.0, tips=_lie("right", 0.5, 1.0))
    assert t is not None and c.mode == Mode.STANDBY and c.sup.degr and not c.sup.crit


@pytest.mark.parametrize("core", ["py", "c"])
def test_the_same_change_on_both_tips_is_terrain(core):
    # the main lift raising the boom 0.5 m, a bench's targets in phase, a solid canopy: both tips together
    c = _core(core)
    c.set_reference("terrain")
    assert _run(c, 0.001, 4.0, tips=lambda t, hl, hr: (hl + min(0.5, 0.5 * t), hr + min(0.5, 0.5 * t))) is None
    assert c.sup.peak_xt_lie < 0.01 and c.mode == Mode.STANDBY


def _sil(core: str, channel: str, fn, t_inj_s: float, dur_s: float, log_dir: str | None = None):
    """The field scenario through the real HAL and emulators; ``channel``'s sensor model warped from t_inj_s."""
    from host_tools.sim.fault_kit import Warped
    from sim_target import lockstep as L
    cfg = L.RunConfig("field", "nrcdc", duration_s=dur_s, core=core, log_dir=log_dir)
    with L.Rig(cfg) as rig:
        sens = rig.side.sensors
        setattr(sens, channel, Warped(getattr(sens, channel), fn, t_inj_s))
        active = safe_at = reset_k = None
        tip_min = 9.0
        for k in range(int(dur_s * 1000)):
            rig.step()
            m = rig.core.mode
            if m == Mode.ACTIVE and active is None:
                active = k
            if m == Mode.SAFE and safe_at is None:
                safe_at = k * 1e-3
                reset_k = k + 200  # an operator reset 0.2 s after SAFE (heal_us is 0.15 s)
            if safe_at is not None and k == reset_k:
                rig.ops.reset()
            pl = rig.side.plant
            tip_min = min(tip_min, pl.tip_left_height_m, pl.tip_right_height_m)
        if safe_at is not None and reset_k < int(dur_s * 1000) - 50:  # a reset pressed: refused, the fault named
            assert rig.core.mode == Mode.SAFE and rig.core.sup.refuse == RefuseReason.FAULT_PRESENT
        return active, safe_at, int(rig.core.sup.latched), int(rig.core.sup.xt_side), tip_min


def test_sil_a_lying_tip_goes_safe_before_the_true_tip_sinks(tmp_path):
    # the left ultrasonic reads long by 1 m/s from 1.7 s (the check has settled): the tip cross-check names it;
    # a reset 0.2 s after SAFE is refused (the main lift moves both tips: nothing can show the lie gone)
    from firmware import seamlog
    from host_tools.dev import core_equiv
    active, safe_at, latched, side, tip_min = _sil("py", "tip_left", lambda v, t: v + t, 1.7, 2.7, str(tmp_path))
    assert active is not None and active < 1000, active  # the loop ran ACTIVE before the lie
    assert safe_at is not None and 1.7 < safe_at < 2.45 and latched & Fault.CROSSCHECK, (safe_at, Fault(latched))
    assert side == -1 and tip_min > 0.3, (side, tip_min)
    # the recorded run replayed through the C core: the same trip, within the replay bound
    r, bad = core_equiv.check(seamlog.read(str(tmp_path / "seam.bin")), False)
    assert not bad, {k: v for k, v in r.items() if k != "outputs"}


def test_sil_c_core_a_gyro_bias_step_is_a_crosscheck():
    # the C controller: the gyro gains 0.04 rad/s from 1.0 s (below the 0.06 rad/s rate plausibility)
    active, safe_at, latched, _, _ = _sil("c", "imu_rate", lambda v, t: v + 0.04, 1.0, 1.6)
    assert active is not None and active < 1000, active
    assert safe_at is not None and 1.0 < safe_at < 1.6 and latched & Fault.CROSSCHECK, (safe_at, Fault(latched))
    assert not latched & Fault.PLAUSIBILITY_RATE, Fault(latched)


@pytest.mark.parametrize("core", ["py", "c"])
def test_a_tip_lie_found_stays_red_in_safe_and_refuses_reset(core):
    # the lie is found in STANDBY (terrain reference), a stroke dropout latches SAFE; in SAFE the main lift moves
    # both tips by the controller's own command, so nothing can show the lie gone: even with the readings back
    # to the truth the fault stays red and a RESET is refused
    c = _core(core)
    c.set_reference("terrain")
    _run(c, 0.001, 4.0, tips=_lie("right", 0.5, 1.0), stop=False)
    assert c.sup.faults & Fault.CROSSCHECK and c.mode == Mode.STANDBY
    for k in range(4000, 4040):  # the stroke silent for 40 ms: STROKE_STALE, critical
        now = k * 1000
        inp = c.inputs
        for name, v in (("imu_roll_rad", -A_RAD), ("imu_rate_rad_s", 0.0), ("tip_left_m", 0.8), ("tip_right_m", 0.8),
                        ("p_a_pa", 3.5e6), ("p_b_pa", 5.0e6), ("valve_spool", 0.0)):
            getattr(inp, name).update(v + 1e-6 * (k % 7), now)
        c.tick(now)
    assert c.mode == Mode.SAFE
    _run(c, 4.04, 5.0)  # every signal back and true (the swing, level ground)
    assert c.sup.faults & Fault.CROSSCHECK and not c.sup.faults & Fault.STROKE_STALE
    assert not c.reset() and c.sup.refuse == RefuseReason.FAULT_PRESENT
