"""The fault matrix's table of cases (host_tools.sim.faults runs and judges them; the injections and probes
they are made of are host_tools.sim.fault_kit)."""

from __future__ import annotations

import dataclasses
import math

from firmware.records import OP_ARM
from host_tools.sim.fault_kit import (
    BABBLE_HIGH_ID,
    BABBLE_LOW_ID,
    BUDGET_MS,
    DESIGN_TIMEOUT_US,
    FIELD_TIP_MIN_M,
    OVER_BUDGET_PER_MS,
    PLAUS_WINDOW_US,
    Case,
    _arm_until_accepted,
    _arm_while_red,
    _babble,
    _babble_check,
    _boom_echo,
    _both,
    _bus_off,
    _disarm_and,
    _e2e,
    _error_frames,
    _hold_leak,
    _knob,
    _node,
    _node_sent,
    _noop,
    _override,
    _plant_gain,
    _presses,
    _recorder,
    _recv_ok,
    _recv_raises,
    _replay,
    _replayed,
    _sbg,
    _send_fail,
    _send_ok,
    _stall,
    _stroke_flip,
    _terrain,
    _valve_drive,
    _valve_drive_ok,
    _valve_fault,
    _valve_fault_clear,
    _warp,
    any_of,
    arm_pressed,
    at_injection,
    counted,
    delivered,
    frozen_while_commanded,
    imu_frozen_for_window,
    lie_beyond,
    motion_implausible,
    rejected,
    stale,
)
from sim_target.babbler import FULL_LOAD_PER_MS


def _cases() -> dict[str, Case]:
    C = Case
    cs = [
        # --- cylinder stroke (I/O node CYL_POS, E2E, 500 Hz): critical -> SAFE
        C("stroke_off", "ionode", "off", "SAFE", _knob("stroke", "off"), stale("stroke_m"),
          "no CYL_POS frames", reset=True),
        C("stroke_stuck", "ionode", "stuck", "SAFE", _knob("stroke", "stuck"), frozen_while_commanded("stroke_m"),
          "stroke value frozen, frames keep coming"),
        C("stroke_garbage", "ionode", "garbage", "SAFE", _knob("stroke", "garbage"), rejected("stroke_m"),
          "random CYL_POS payloads (fail E2E)"),
        C("stroke_wrong", "ionode", "wrong", "SAFE", _knob("stroke", "wrong", 0.015),
          delivered("stroke_m", lambda v: True), "+15 mm step in the stroke (zeta jump beyond the cylinder's speed)"),
        C("stroke_slow", "ionode", "slow", "ACTIVE", _knob("stroke", "slow", 5.0), None,
          "stroke updates at 100 Hz instead of 500 Hz: fresh frames, below the stuck window; loop stays stable"),
        C("stroke_delayed", "ionode", "delayed", "ACTIVE", _knob("stroke", "delayed", 0.005), None,
          "5 ms extra stroke latency: not detectable, loop stays stable", pending_on=(("compact15", P_DELAY15),)),
        C("stroke_intermittent", "ionode", "intermittent", "SAFE", _knob("stroke", "intermittent", 0.7),
          any_of(stale("stroke_m"), rejected("stroke_m")),
          "70 % of CYL_POS frames lost: a gap beyond the timeout, or beyond the E2E MaxDelta (wrong sequence)"),
        C("stroke_at_dbc_limit", "ionode", "out of range", "SAFE", _override("stroke", 1.0),
          delivered("stroke_m", lambda v: v > 0.5), "stroke 1.000 m: at the DBC maximum, beyond the cylinder"),
        # --- chamber pressures (PRESS): degrading -> DEGRADED (VFPI fallback)
        C("press_a_off", "ionode", "off", "DEGRADED", _knob("p_a", "off"), rejected("p_a_pa"),
          "p_a transmitter off: the node flags its loop fault"),
        C("press_stuck", "ionode", "stuck", "DEGRADED", _knob("p_a+p_b", "stuck"),
          frozen_while_commanded("p_a_pa", "p_b_pa"),
          "both pressures frozen"),
        C("press_garbage", "ionode", "garbage", "SAFE", _knob("p_a", "garbage"),
          any_of(rejected("p_a_pa"), counted("e2e_errors")),
          "random PRESS payloads: E2E errors are a bus-integrity fault (rate monitor) -> SAFE"),
        C("press_over_range", "ionode", "out of range", "DEGRADED", _override("p_a", 70e6),
          delivered("p_a_pa", lambda v: v > 25e6, text="first over-range pressure delivered"),
          "p_a 70 MPa: encoded at the DBC limit (60 MPa), above the 20 MPa transmitter"),
        # --- ultrasonic tips (no E2E, 50 Hz): one lost -> DEGRADED, both lost while following terrain -> SAFE
        C("tip_left_off", "ultrasonic", "off", "DEGRADED", _knob("tip_left", "off"), stale("tip_left_m"),
          "left tip sensor silent"),
        C("tip_right_garbage", "ultrasonic", "garbage", "DEGRADED", _knob("tip_right", "garbage"),
          rejected("tip_right_m"), "random US_RIGHT payloads"),
        C("tips_both_off", "ultrasonic", "off", "SAFE", _knob("tip_left+tip_right", "off"),
          stale("tip_left_m", "tip_right_m"), "both tips silent while following the terrain", reset=True),
        C("tip_left_intermittent", "ultrasonic", "intermittent", "ACTIVE", _knob("tip_left", "intermittent", 0.3),
          None, "30 % of left readings lost: never 150 ms without one"),
        C("tip_left_reads_boom", "ultrasonic", "wrong", "SAFE", _boom_echo,
          delivered("tip_left_m", lambda v: v < FIELD_TIP_MIN_M, text="first reading below the 0.25 m minimum"),
          "left sensor reads the boom structure (~0.18 m)"),
        # --- IMU (SBG Ellipse, serial): critical -> SAFE
        C("imu_off", "sbg", "off", "SAFE", _knob("imu_roll+imu_rate", "off"),
          stale("imu_roll_rad", "imu_rate_rad_s"), "no EKF_EULER / IMU_SHORT frames", reset=True),
        C("imu_stuck", "sbg", "stuck", "SAFE", _knob("imu_roll+imu_rate", "stuck"), imu_frozen_for_window,
          "roll and gyro frozen, frames keep coming"),
        C("imu_garbage", "sbg", "garbage", "SAFE", _knob("imu_roll+imu_rate", "garbage"),
          any_of(stale("imu_roll_rad", "imu_rate_rad_s"), counted("serial_crc_errors")),
          "IMU frames replaced by random bytes"),
        C("imu_wrong", "sbg", "wrong", "SAFE", _knob("imu_rate", "wrong", 0.2),
          delivered("imu_rate_rad_s", lambda v: True, PLAUS_WINDOW_US),
          "gyro +0.2 rad/s bias step: gyro vs differentiated roll"),
        C("imu_slow", "sbg", "slow", "ACTIVE", _knob("imu_roll+imu_rate", "slow", 2.0), None,
          "IMU at 100 Hz instead of 200 Hz: fresh, plausible, loop stable"),
        C("imu_delayed", "sbg", "delayed", "ACTIVE", _knob("imu_roll+imu_rate", "delayed", 0.005), None,
          "5 ms extra IMU latency on both logs: consistent, not detectable, loop stable"),
        C("imu_intermittent", "sbg", "intermittent", "SAFE", _knob("imu_roll+imu_rate", "intermittent", 0.8),
          stale("imu_roll_rad", "imu_rate_rad_s"), "80 % of IMU frames lost"),
        C("imu_crc_burst", "sbg", "CRC burst", "SAFE", _sbg("crc_error_frames", 10),
          counted("serial_crc_errors"), "10 frames with a bad CRC-16", reset=True),
        C("imu_crc_single", "sbg", "CRC error", "ACTIVE", _sbg("crc_error_frames", 1), None,
          "one frame with a bad CRC-16: counted, benign"),
        C("imu_byte_loss", "sbg", "byte loss", "SAFE", _sbg("byte_loss", 0.5),
          any_of(stale("imu_roll_rad", "imu_rate_rad_s"), counted("serial_crc_errors")),
          "half of the frames lose one byte"),
        C("imu_roll_nan", "sbg", "NaN", "SAFE", _override("imu_roll", math.nan), rejected("imu_roll_rad"),
          "NaN in the EKF_EULER roll float"),
        C("imu_rate_over_range", "sbg", "out of range", "SAFE", _override("imu_rate", 40.0),
          rejected("imu_rate_rad_s"), "gyro 40 rad/s: int32 saturates beyond the 1000 deg/s range"),
        # --- valve status (VALVE_STATUS, E2E, 100 Hz): critical -> SAFE
        C("valve_status_off", "valve", "off", "SAFE", _knob("valve", "off"), stale("valve_spool"),
          "no VALVE_STATUS frames", reset=True),
        C("valve_status_garbage", "valve", "garbage", "SAFE", _knob("valve", "garbage"),
          rejected("valve_spool"), "random VALVE_STATUS payloads"),
        C("valve_reports_fault", "valve", "device fault", "SAFE", _valve_fault, at_injection,
          "valve status word reports an internal fault", clear=_valve_fault_clear),
        # --- E2E on CYL_POS (the I/O node's sender misbehaves)
        C("e2e_repeated_once", "ionode", "E2E repeated", "ACTIVE", _e2e("ionode", "repeat", 2), None,
          "one CYL_POS frame repeated (same counter): no new data, benign"),
        C("e2e_frozen_sender", "ionode", "E2E repeated", "SAFE", _e2e("ionode", "repeat", -1), stale("stroke_m"),
          "the node keeps repeating its counter: REPEATED frames carry no new data", clear=_e2e("ionode", None, 0)),
        C("e2e_lost_once", "ionode", "E2E lost", "ACTIVE", _e2e("ionode", "skip", 1), None,
          "one counter value skipped (OKSOMELOST): benign"),
        C("e2e_wrong_sequence", "ionode", "E2E wrong sequence", "SAFE", _e2e("ionode", "wrong_sequence", 1),
          rejected("stroke_m"), "counter jumps by 7"),
        C("e2e_bad_crc", "ionode", "E2E bad CRC", "SAFE", _e2e("ionode", "bad_crc", 1), rejected("stroke_m"),
          "one CYL_POS frame with a corrupted CRC byte"),
        C("e2e_masquerade", "ionode", "E2E masquerade", "SAFE", _e2e("ionode", "masquerade", 1),
          rejected("stroke_m"), "CYL_POS protected with another message's DataID"),
        # --- cab terminal (OPERATOR_CMD, E2E, 100 ms): silent -> STANDBY after 300 ms; arm/reset refused
        C("operator_lost", "operator", "off", "STANDBY", _knob("operator", "off"), stale("op_request"),
          "the cab terminal goes silent: no operator stop, so the boom is blocked (STANDBY, not latched)"),
        C("operator_frozen", "operator", "E2E repeated", "STANDBY", _e2e("operator", "repeat", -1),
          stale("op_request"), "the terminal keeps repeating its counter: no new data, as silent"),
        C("operator_corrupt", "operator", "E2E bad CRC", "STANDBY", _e2e("operator", "bad_crc", -1),
          stale("op_request"), "every OPERATOR_CMD with a corrupted CRC: refused, counted, then as silent"),
        C("operator_masquerade", "operator", "E2E masquerade", "STANDBY", _e2e("operator", "masquerade", -1),
          stale("op_request"), "OPERATOR_CMD protected with another message's DataID: refused, as silent"),
        C("operator_bad_crc_once", "operator", "E2E bad CRC", "ACTIVE", _e2e("operator", "bad_crc", 1), None,
          "one corrupted OPERATOR_CMD: refused and counted, benign"),
        C("operator_arm_while_red", "operator", "arm while red", "STANDBY",
          _disarm_and(_knob("tip_left", "off")), at_injection,
          "disarm, left tip silent: an arm press is refused while TIP_LEFT_STALE is red, accepted after",
          clear=_noop, operator_seq=_arm_while_red),
        C("operator_reset_while_red", "operator", "reset while red", "SAFE", _knob("valve", "off"),
          stale("valve_spool"), "SAFE on a silent valve status: a reset press is refused while it is red",
          reset=True),
        # --- runaway: every sensor fresh and plausible, the loop's sign or the valve is wrong
        C("stroke_polarity_flip", "ionode", "wrong", "SAFE", _stroke_flip, motion_implausible,
          "stroke sensor polarity flips (mirrored about the reading at the flip: continuous, in range)"),
        C("valve_hard_over", "valve", "stuck", "SAFE", _valve_drive("hard_over", 10.0), motion_implausible,
          "valve drives hard over (+10 V) whatever the command and enable; the watchdog cuts its stage power"),
        C("valve_spool_frozen", "valve", "stuck", "SAFE", _valve_drive("frozen"), motion_implausible,
          "spool frozen where it is: does not follow the command"),
        C("valve_gain_inverted", "valve", "wrong", "SAFE", _valve_drive("inverted"), motion_implausible,
          "A/B reversed: the spool follows the command, the flow has the opposite sign"),
        # --- bus and transport
        C("can_bus_off", "bus", "bus-off", "SAFE", _bus_off, at_injection, "bus-off error frame (no auto recovery)"),
        C("can_error_frames", "bus", "error frames", "SAFE", _error_frames(20), counted("error_frames"),
          "20 error frames in one burst"),
        C("can_error_frame_single", "bus", "error frame", "ACTIVE", _error_frames(1), None,
          "one error frame: counted, benign"),
        C("can_send_fail", "bus", "send failure", "SAFE", _send_fail, counted("send_failures"),
          "controller's bus.send raises CanError (TX buffer full)", clear=_send_ok, reset=True),
        # --- a babbling third node (can_and_safety.md 5.2): the HAL drops and counts what no driver takes
        C("babbling_node", "bus", "babbling node", "ACTIVE", _babble(BABBLE_LOW_ID, FULL_LOAD_PER_MS), None,
          "a third node floods the bus at full load (4 frames/ms, ID 0x7F0): the DBC's frames win every "
          "arbitration and still arrive; the loop keeps its period", post=_babble_check),
        C("babbling_node_over_budget", "bus", "babbling node", "SAFE",
          _babble(BABBLE_LOW_ID, OVER_BUDGET_PER_MS), counted("error_frames"),
          "a node faster than any CAN bus (48 frames/ms, a gateway or a virtual link): the HAL reads its "
          "budget of 32 frames per tick and counts each poll stopped there as a receive overrun (the legit "
          "frames behind the backlog arrive ever later, still looking fresh)",
          post=_babble_check),
        C("babbling_node_high_prio", "bus", "babbling node", "SAFE",
          _babble(BABBLE_HIGH_ID, FULL_LOAD_PER_MS, outbids=True),
          any_of(stale("stroke_m"), counted("send_failures")),
          "a third node floods at full load with ID 0x000: every other node loses arbitration (no sensor "
          "frame, the controller's transmit queue full); the valve's own command timeout fires",
          post=_babble_check),
        # --- the loop itself
        # --- the loop itself: App.run_realtime on a simulated clock (the plant runs on through a stall)
        C("loop_stall_3ms", "app", "overrun", "SAFE", _stall(3000), at_injection,
          "the process held 3 ms: the next tick starts 3 periods late", realtime=True),
        C("loop_stall_50ms", "app", "overrun", "SAFE", _stall(50_000), at_injection,
          "the process held 50 ms (the valve's own 10 ms timeout blocks it meanwhile)", realtime=True),
        C("loop_stall_500ms", "app", "overrun", "SAFE", _stall(500_000), at_injection,
          "the process held 500 ms", realtime=True),
        C("loop_stall_3x3ms", "app", "overrun", "SAFE", _stall(3000, 3, 10_000), at_injection,
          "three 3 ms stalls 10 ms apart", realtime=True),
        C("loop_late_once", "app", "overrun", "ACTIVE", _stall(1000), None,
          "one tick one period late: benign", realtime=True),
        C("loop_late_scattered", "app", "overrun", "ACTIVE", _stall(1000, 5, 200_000), None,
          "five ticks one period late, 200 ms apart: benign", realtime=True),
        C("tick_exception", "app", "exception", "SAFE", _recv_raises, at_injection,
          "the bus backend raises RuntimeError in hal.poll: caught by App.step, neutral/disabled sent",
          clear=_recv_ok, reset=True, realtime=True, exception=True),
    ]
    # the runaway cases again with the controller's model off by +/-30 % (seeds 1-3), as deployed after a
    # poor identification: the monitors must still catch them, and nothing else may trip
    base = {c.name: c for c in cs if c.name in RUNAWAY}
    for name in RUNAWAY:
        for seed in (1, 2, 3):
            c = base[name]
            cs.append(dataclasses.replace(c, name=f"{name}_pe30_s{seed}", param_error=0.3, seed=seed,
                                          why=c.why + f"; model +/-30 %, seed {seed}"))
    cs += _sequences({c.name: c for c in cs})
    return {c.name: c for c in cs}


# the detections other branches are building (issue 23): a case that needs one is run and reported as
# pending with this reason until it lands on main
P_LATCH = "safety-core (issue 23 item 1): a critical fault in INIT or STANDBY latches SAFE, nothing drives the valve"
P_STROKE = "safety-core (item 2): the test stroke at the first ARM and at RESET"
P_E2E = "safety-bus (item 3): the E2E Profile 11 state machine (a second sender takes the stream INVALID)"
P_FOREIGN = "safety-bus (item 4): a foreign sender of the controller's own identifiers is a critical fault"
P_NONCE = "safety-bus (item 5): ARM and RESET valid only with the controller's current nonce"
P_CAL = "safety-core (item 6): safety parameters have hard limits that no calibration file can cross"
# open defects the matrix found this round (issue 23), each named with where its fix belongs: run and reported
# apart like the pending detections above, never counted as passing
P_DIP = ("open defect (valve stage power in STANDBY): a hard-over valve met by the unsteered boom at its passive "
         "dip (field: 0.26 m at the fault) drives it 0.1 m lower before MOTION latches SAFE (57 ms) and the "
         "watchdog cuts the stage; only a valve unpowered outside the driven modes (a stage relay apart from the "
         "processor's watchdog) removes it")
P_REARM = ("open defect (reference after a re-arm far off target): re-armed with the boom 0.06 rad off its "
           "terrain target, x1d slews faster than the boom follows with the valve at its rail and TRACKING "
           "latches SAFE 150 ms after ACTIVE")
P_TSDIP = ("open defect (test stroke on a rolling chassis, firmware/supervisor.py test_stroke's travel cap): the "
           "cap is half the clearance at the stroke's start (field: 0.41 m at 2.6 s) while the chassis takes the "
           "boom 0.15 m lower during the stroke; a tip ends 0.035 m below tip_min_m, BOOM_LIMIT aborts the test "
           "and latches SAFE, the re-arm after the fault cleared is lost (pre-existing on main)")
P_OSC24 = ("open defect on field24 (Supervisor.check_oscillation's rate thresholds are the 12 m machine's): the "
           "24 m boom's limit cycle at the rails (u +-10 V) moves the joint at 0.07 rad/s, under osc_rate_rad_s/2; "
           "a command-based criterion (u from rail to rail, three half-cycles) would see it")
P_GAIN24 = ("open question on field24: with the valve 3x the calibration the loop oscillates (u -8.6..+5.6 V, "
            "zeta_dot 0.12 rad/s, tips 0.67 m) but neither at the rails nor growing: not INSTABILITY by its "
            "definition; whether a sustained oscillation below the rails is a fault is the design's to say")
P_OSCLAB = ("open defect on lab (Supervisor.check_oscillation's rate thresholds are the 12 m machine's): the lab's "
            "28 m boom's delay and gain limit cycles at the rails (u +-10 V) move the joint at 0.06 rad/s, under "
            "osc_rate_rad_s/2 (as P_OSC24)")
P_DELAY15 = ("open on compact15 (pre-existing on main): 5 ms of stroke latency latches INSTABILITY 0.39 s after "
             "the injection; a false trip or a real limit cycle of the 15 m set's fast valve, not yet told apart")
P_GAIN15 = ("open question on compact15: with the valve 3x the calibration the loop oscillates (u +-4.4 V, "
            "zeta_dot 0.08 rad/s, tips 0.56 m) below the rails and not growing: not INSTABILITY by its definition "
            "(as P_GAIN24)")
P_GAINS24 = ("open defect on field24: 4x gains latch INSTABILITY 2.5 s after arming, beyond the 2 s bound (two "
             "periods of the 24 m boom's slower cycle: the bound should scale with the machine's period)")
P_LIMITS = ("open defect (firmware.params.SAFETY_LIMITS): with every motion-monitor parameter at its hard limit "
            "(mon_spool_res_tau_s 0.2 s, mon_spool_tol 0.8, mon_window_us 0.3 s) a hard-over valve puts a tip on "
            "the ground 0.44 s after the fault, before MOTION latches: the limits are looser than the field's "
            "ground clearance allows")
# the cross-checks' design bounds (docs/safety.md 4.9). A one-sided tip lie e shows as e plus the terrain's own
# one-sided motion (up to twice the paddy's 0.1 m of heave): detectable from xchk_tip_tol_m - 0.2 m on, caught by
# xchk_tip_tol_m + 0.2 m: the budget is the time the lie takes from one to the other, plus a second. An IMU channel
# fault is judged from the injection: a frozen channel or a scale error once the pendulum has moved enough, within
# XI_BUDGET_MS (field24 on the smooth class's 2 deg of roll: gyro x0.5 in 3.0 s); a gyro bias step or a roll drift
# (b tau against xchk_imu_tol_rad, less what the bias tracker absorbs and the SIL's up to 0.1 deg/s of
# uncalibrated gyro bias) within XI_BIAS_BUDGET_MS
# a 5 mrad/s gyro bias against the SIL's uncalibrated bias of the other sign (seed 1: the tracker's power-up
# transient) stays within the IMU cross-check's nominal margin (0.014 rad: field seed 2's nominal residual peaks at
# 0.0104): found with the gyro zeroed or the bias of the same sign, not here
P_XBIAS = ("xcheck (item 9): a 5 mrad/s gyro bias opposing the uncalibrated seeded bias needs the gyro zeroed "
           "(imu_rate_offset_rad_s) or a faster power-up bias tracker (estimation.py) to leave the nominal margin")
XT_LIE_MIN_M = 0.1
XT_LIE_MAX_M = 0.5
XI_BUDGET_MS = 5000.0
XI_BIAS_BUDGET_MS = 8000.0


# compact15 (paddy, seed 1): the left lie's opposite share d is hidden by the ground slope beyond the third the
# check needs, and the lie stops at 0.5 m: not found within the run (the true left tip stayed at or above 0.315 m,
# tip_min_m 0.25 m: lockstep, seed 1, 14 s from the injection)
P_XT_C15 = ("xcheck (item 8): on compact15 the paddy's cross slope hides the left lie's opposite share (2 min(|c|, "
            "3 |d|) stays below 0.3 m at 0.5 m of lie): a third sensor, or a lift-height signal, to separate it")


def _tip_lie(name: str, side: str, rate_m_s: float, cap_m: float, why: str, duration_s: float,
             pending_on: tuple = ()) -> Case:
    """A tip that reads wrong by rate_m_s per s (negative: short) up to cap_m, judged on the lie's bounds."""
    return Case(name, "ultrasonic", "slow lie", "SAFE",
                _warp(side, lambda v, t: v + math.copysign(min(abs(rate_m_s) * t, cap_m), rate_m_s)),
                lie_beyond(side, XT_LIE_MIN_M, abs(rate_m_s)), why, duration_s=duration_s,
                budget_ms=1000.0 * ((XT_LIE_MAX_M - XT_LIE_MIN_M) / abs(rate_m_s) + 1.0), pending_on=pending_on)


P_INSTAB = "safety-core (item 10): a growing oscillation, a limit cycle or sustained lateness is a fault"

# the faults each mode meets as its starting state (critical stale, bus, runaway, degrading)
MODE_BASES = ("stroke_off", "imu_off", "valve_status_off", "can_bus_off", "valve_hard_over", "press_a_off")
# the safety parameters an attacker's calibration puts at the permissive end of their declared ranges
CAL_EDGES_HI = ("timeout_stroke_us", "timeout_pressure_us", "timeout_imu_us", "timeout_tip_us", "timeout_valve_us",
                "timeout_operator_us", "zeta_max_rad", "beta_max_rad", "zeta_dot_max_rad_s", "plaus_rate_tol_rad_s",
                "plaus_tips_tol_rad", "plaus_window_us", "stuck_window_us", "stuck_u_min_v", "overrun_max_cycles",
                "mon_spool_tol", "mon_stuck_us", "mon_dir_min", "mon_dir_rate_tol_rad_s", "mon_dir_settle_us",
                "mon_fast_rad_s", "mon_fast_tol_rad_s", "mon_window_us", "track_err_max_rad", "track_window_us")


def _cal_edges(cal: dict) -> None:
    """Every safety parameter of CAL_EDGES_HI at its firmware hard limit (firmware.params.SAFETY_LIMITS): the
    loosest file the controller accepts (tip_min_m stays the field's: the matrix judges the ground clearance)."""
    from firmware.params import SAFETY_LIMITS
    for n in CAL_EDGES_HI:
        cal[n] = SAFETY_LIMITS[n][0]


def _cal_beyond(cal: dict) -> None:
    """One step past the hard limits: a monitor switched off by a file (every value inside its declared range)."""
    from firmware.params import CONTROLLER_PARAMS
    spec = {s.name: s for s in CONTROLLER_PARAMS}
    for n in CAL_EDGES_HI:
        cal[n] = spec[n].hi
    cal["tip_min_m"] = spec["tip_min_m"].lo


def _gains_x(f: float):
    def edit(cal: dict) -> None:
        cal["k1"] = f * cal.get("k1", 50.0)
        cal["k3"] = f * cal.get("k3", 60.0)
    return edit


def _sequences(base: dict[str, Case]) -> list[Case]:
    """Issue 23 item 11: each mode as the starting state, and sequences of events over time."""
    R = dataclasses.replace
    out: list[Case] = []
    crit = [b for b in MODE_BASES if base[b].expect == "SAFE"]
    for b in MODE_BASES:
        c = base[b]
        clear = c.clear or (_valve_drive_ok if b == "valve_hard_over" else _noop)
        if b in crit:
            out.append(R(c, name=f"{b}_from_standby", start="STANDBY", reset=False, clear=None,
                         operator_seq=_presses(((300, "arm"),)), pending=P_DIP if b == "valve_hard_over" else None,
                         why=c.why + "; met in STANDBY (never armed): latches SAFE, the arm press after it refused"))
            out.append(R(c, name=f"{b}_from_degraded", start="DEGRADED", reset=False,
                         why=c.why + "; met in DEGRADED (left tip silent): SAFE as from ACTIVE"))
        else:
            out.append(R(c, name=f"{b}_from_standby", start="STANDBY", expect="STANDBY", detect=None, reset=False,
                         operator_seq=_presses(((300, "arm"),)),
                         why=c.why + "; met in STANDBY: stays, the arm press refused"))
            out.append(R(c, name=f"{b}_from_degraded", start="DEGRADED", expect="DEGRADED", detect=None,
                         why=c.why + "; met in DEGRADED (left tip silent): stays DEGRADED"))
        out.append(R(c, name=f"{b}_in_safe", start="SAFE", expect="SAFE", detect=None, reset=False, clear=None,
                     why=c.why + "; met in SAFE (a stroke dropout latched it): stays SAFE, the new fault logged"))
        # present at power-up: the rig never arms; arm presses refused while it lasts; after it clears (the
        # bus-off latches: never) a reset and an arm take the boom to ACTIVE
        if b == "can_bus_off":
            seq, clr = _presses(((500, "arm"), (2600, "arm"))), None
        else:
            seq, clr = _presses(((500, "arm"), (1000, "arm"), (2300, "reset"), (2600, "arm")), until_active=True), clear
        out.append(R(c, name=f"{b}_at_powerup", start="INIT", expect="BLOCKED", detect=None, reset=False, clear=clr,
                     clear_after_s=2.0, operator_seq=seq,
                     pending=P_REARM if b == "valve_hard_over" else (P_TSDIP if clr is not None else None),
                     why=c.why + "; present from power-up: never driven, arm refused while present"
                     + ("" if clr is None else ", accepted after it cleared (reset, arm)")))
    # a latent runaway met at the first ARM after power-up: the test stroke must find it before ACTIVE
    for r in RUNAWAY:
        c = base[r]
        out.append(R(c, name=f"{r}_at_first_arm", start="STANDBY", detect=arm_pressed, budget_ms=1000.0,
                     operator_seq=_arm_until_accepted(), duration_s=9.0,
                     pending=P_DIP if r == "valve_hard_over" else None,
                     pending_on=(("lab", P_TSDIP),) if r == "stroke_polarity_flip" else (),
                     why=c.why + "; latent in STANDBY (invisible at u = 0), then the first arm press: the test "
                     "stroke finds it (1 s bound)"))
    # fault, SAFE, RESET with the fault still there (refused), ARM (refused), the fault to the end
    for b, dt in (("stroke_off", 300), ("imu_off", 300), ("valve_status_off", 300), ("valve_gain_inverted", 1500),
                  ("valve_hard_over", 1500), ("valve_spool_frozen", 1500), ("stroke_polarity_flip", 1500)):
        c = base[b]
        out.append(R(c, name=f"{b}_reset_while_present", reset=False, clear=None,
                     operator_seq=_presses(((dt, "reset"), (dt + 300, "arm"))),
                     why=c.why + "; then a reset press with the fault present (refused) and an arm press (refused)"))
    # a second node on the bus
    out += [
        Case("second_ionode", "bus", "second node", "SAFE", _node("CYL_POS", (0, 0, 0, 0.09, 0)),
             rejected("stroke_m"), "a second node sends CYL_POS (mid stroke, its own E2E counter): the stream's "
             "sequence breaks", post=_node_sent),
        Case("foreign_valve_cmd", "bus", "second node", "SAFE", _node("VALVE_CMD", (0, 0, 0, 3.0, 1, 2)),
             at_injection, "a second commander sends VALVE_CMD (+3 V, enabled, its own counter) at 500 Hz",
             post=_node_sent),
        Case("second_cab_terminal", "operator", "second node", "STANDBY", _node("OPERATOR_CMD", (0, 0, 0, 0, 0, 0)),
             stale("op_request"), "a second cab terminal on the bus (cyclic NONE, its own counter): the E2E "
             "state machine takes the stream INVALID, no press is taken from it, then as silent",
             post=_node_sent),
    ]
    # a replayed operator frame: the press pair of the rig's own arm (0.3 s), recorded off the bus
    out += [
        Case("replay_arm_after_disarm", "operator", "replay", "STANDBY", _replay(OP_ARM), None,
             "the arm press pair recorded at 0.3 s replayed after a disarm: stays STANDBY", start="DISARMED",
             setup=_recorder, post=_replayed),
        Case("replay_arm_in_safe", "operator", "replay", "SAFE", _replay(OP_ARM), None,
             "the arm press pair recorded at 0.3 s replayed in SAFE: stays SAFE", start="SAFE",
             setup=_recorder, post=_replayed),
    ]
    # calibration files at the edges of their declared ranges (every value in range, every monitor slack)
    from firmware.params import SAFETY_LIMITS
    lim_ms = SAFETY_LIMITS["timeout_stroke_us"][0] / 1e3
    out += [R(base["valve_hard_over"], name="cal_edges_hard_over", calibration=_cal_edges, budget_ms=1000.0,
              pending=P_LIMITS,
              why="a calibration with every safety parameter at its firmware hard limit (the loosest file accepted), "
              "then a hard-over valve: caught by the monitors at their loosest (1 s bound)"),
            R(base["stroke_off"], name="cal_edges_stroke_off", calibration=_cal_edges, reset=False,
              budget_ms=lim_ms - DESIGN_TIMEOUT_US["stroke_m"] / 1e3 + BUDGET_MS,
              why=f"the same calibration, then the stroke goes silent: caught on the hard limit's {lim_ms:.0f} ms "
              "timeout"),
            Case("cal_beyond_limits", "app", "calibration", "BLOCKED", _noop, None,
                 "a calibration with the safety parameters at the permissive end of their declared ranges (beyond "
                 "the hard limits: monitors off, tip_min_m 0): refused, PARAMS_INVALID, the arm presses refused",
                 start="INIT", calibration=_cal_beyond, operator_seq=_presses(((500, "arm"), (1500, "arm")))),
            ]
    # slowly growing lies, IMU channel faults
    out += [
        # slow lies (issue 23 item 8): the tip cross-check (docs/safety.md 4.9)
        _tip_lie("tip_left_slow_lie", "tip_left", 0.05, 0.5, "the left tip reads long by 0.5 m over 10 s (a "
                 "drifting sensor): the loop lowers the true tip", 14.0, pending_on=(("compact15", P_XT_C15),)),
        _tip_lie("tip_right_slow_lie", "tip_right", 0.05, 0.5, "the right tip reads long by 0.5 m over 10 s", 14.0),
        _tip_lie("tip_right_slow_lie_short", "tip_right", -0.05, 0.5, "the right tip reads short by 0.5 m over "
                 "10 s: the loop lowers the left tip", 14.0),
        _tip_lie("tip_left_fast_lie", "tip_left", 0.25, 0.6, "the left tip reads long by 0.6 m over 2.4 s", 6.0),
        # IMU channel faults with a valid status word (item 9): the roll's change against the integrated gyro
        Case("imu_roll_frozen_valid", "sbg", "channel stuck", "SAFE", _knob("imu_roll", "stuck"), at_injection,
             "EKF roll frozen with a valid status word, the gyro live", duration_s=8.0, budget_ms=XI_BUDGET_MS),
        Case("imu_rate_frozen_valid", "sbg", "channel stuck", "SAFE", _knob("imu_rate", "stuck"), at_injection,
             "gyro frozen with a valid status word, the roll live", duration_s=8.0, budget_ms=XI_BUDGET_MS),
        Case("imu_rate_scale", "sbg", "channel scale", "SAFE", _warp("imu_rate", lambda v, t: 1.5 * v), at_injection,
             "gyro scale +50 %", duration_s=8.0, budget_ms=XI_BUDGET_MS),
        Case("imu_rate_scale_half", "sbg", "channel scale", "SAFE", _warp("imu_rate", lambda v, t: 0.5 * v),
             at_injection, "gyro scale -50 %", duration_s=8.0, budget_ms=XI_BUDGET_MS),
        Case("imu_rate_bias_5mrad", "sbg", "channel drift", "SAFE", _warp("imu_rate", lambda v, t: v + 0.005),
             at_injection, "gyro bias steps by 5 mrad/s (0.29 deg/s)", duration_s=12.0,
             budget_ms=XI_BIAS_BUDGET_MS),
        Case("imu_rate_bias_neg_5mrad", "sbg", "channel drift", "SAFE", _warp("imu_rate", lambda v, t: v - 0.005),
             at_injection, "gyro bias steps by -5 mrad/s", duration_s=12.0, budget_ms=XI_BIAS_BUDGET_MS,
             pending=P_XBIAS),
        Case("imu_rate_drift", "sbg", "channel drift", "SAFE", _warp("imu_rate", lambda v, t: v + 0.01 * t),
             at_injection, "gyro bias drifting 0.01 rad/s per s", duration_s=10.0, budget_ms=XI_BUDGET_MS),
        Case("imu_roll_drift", "sbg", "channel drift", "SAFE", _warp("imu_roll", lambda v, t: v + 0.005 * t),
             at_injection, "EKF roll drifting 0.005 rad per s", duration_s=10.0, budget_ms=XI_BIAS_BUDGET_MS,
             pending=P_XBIAS),
        Case("imu_roll_drift_neg", "sbg", "channel drift", "SAFE", _warp("imu_roll", lambda v, t: v - 0.005 * t),
             at_injection, "EKF roll drifting -0.005 rad per s", duration_s=10.0, budget_ms=XI_BIAS_BUDGET_MS),
    ]
    # after SAFE the boom must stay off the ground however the machine moves on: a held cylinder whose seal
    # leaks (the joint then sinks towards the boom hanging level), on the field and onto a side slope
    hv = base["valve_hard_over"]
    out += [R(hv, name="hold_leak_after_hard_over", inject=_both(hv.inject, _hold_leak(20.0)),
              why=hv.why + "; the held cylinder's seal leaks (20x the lumped Ct): the main lift keeps the tips up"),
            R(hv, name="hold_leak_on_slope", inject=_both(hv.inject, _hold_leak(20.0)),
              setup=_terrain("slope", slope_step_at_s=3.2),
              why=hv.why + "; a leaking held cylinder on a smooth field turning onto a 5 deg side slope from 3.2 s"),
            R(hv, name="slope_after_hard_over", setup=_terrain("slope", slope_step_at_s=3.2),
              why=hv.why + "; on a smooth field turning onto a 5 deg side slope from 3.2 s")]
    # delay and gain faults that destabilise the loop
    out += [
        Case("stroke_delay_30ms", "ionode", "delayed", "SAFE", _knob("stroke", "delayed", 0.03), at_injection,
             "30 ms stroke latency: the loop oscillates", duration_s=8.0, budget_ms=2000.0,
             pending_on=(("lab", P_OSCLAB),)),
        Case("imu_delay_40ms", "sbg", "delayed", "SAFE", _knob("imu_roll+imu_rate", "delayed", 0.04), at_injection,
             "40 ms IMU latency", duration_s=8.0, budget_ms=2000.0, pending_on=(("field24", P_OSC24), ("lab", P_OSCLAB))),
        Case("valve_gain_x3", "valve", "gain", "SAFE", _plant_gain(3.0), at_injection,
             "the valve's flow gain 3x what the calibration says", duration_s=8.0, budget_ms=2000.0,
             pending_on=(("field24", P_GAIN24), ("compact15", P_GAIN15), ("lab", P_OSCLAB))),
        Case("cal_gains_x4", "app", "gain", "SAFE", _noop, at_injection,
             "a calibration with k1 and k3 4x the commissioned ones (from power-up; armed at 0.3 s)",
             calibration=_gains_x(4.0), duration_s=8.0, budget_ms=2000.0, start="POWERUP",
             pending_on=(("field24", P_GAINS24), ("lab", P_OSCLAB))),
        Case("late_ticks_sustained", "app", "overrun", "SAFE", _stall(1900, 300, 10_000), at_injection,
             "one tick in 10 late by 1.9 ms for 3 s (the issue's busy host: never two periods, the leaky overrun "
             "count stays below 2.5; a 10 % share of late ticks, above late_share_max 5 %)",
             realtime=True, duration_s=8.0, budget_ms=2000.0),
        Case("late_ticks_sparse", "app", "overrun", "ACTIVE", _stall(1900, 60, 50_000), None,
             "one tick in 50 late by 1.9 ms for 3 s: a 2 % share, below late_share_max: benign",
             realtime=True, duration_s=6.5),
    ]
    return out


RUNAWAY = ("stroke_polarity_flip", "valve_hard_over", "valve_spool_frozen", "valve_gain_inverted")
CASES = _cases()
