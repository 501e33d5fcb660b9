"""Supervisor and modes (design.md "Safety concept", can_and_safety.md 4.5).

check_inputs() runs first in the tick (freshness, sample status, stuck, link health, overrun);
check_estimates() runs right after estimation (NaN, limits, plausibility) and decides the mode.

Critical faults (-> SAFE, latched until reset() with every monitor green): stroke/IMU/valve-status stale
or bad, stroke/IMU stuck, rate plausibility, the IMU cross-check (roll vs integrated gyro), link (bus-off, send failures, error-frame / CRC / E2E rates,
valve fault), overrun, non-finite, boom limits. Degrading (-> DEGRADED, clears itself): pressures stale,
bad or stuck (pressure-based law replaced by VFPI), one tip lost or tip plausibility (terrain target
held); both tips lost or the tip cross-check (one ultrasonic lies) -> SAFE when following terrain, else DEGRADED. Safe state: u_v = 0, enable False.

The mode logic is one table, TRANSITIONS (mode x event -> mode, action), used by both cores: the C core's
copy is generated from it (firmware/c/gen_headers.py -> ob_modes.h) and docs/safety.md prints it
(``python -m firmware.supervisor --table``; tests/test_safety_table.py fails when either is stale).
"""

from __future__ import annotations

import math
from array import array

from firmware.estimation import Estimator
from firmware.fmath import AGE_CAP_US, U32
from firmware.records import H_S, Fault, Inputs, Mode, RefuseReason, Sample, SampleStatus, TestStrokeResult

_ST_OK = SampleStatus.OK
_ST_NO = SampleStatus.NO_DATA
_ST_RANGE = SampleStatus.OUT_OF_RANGE
_ST_E2E = SampleStatus.E2E_ERROR
_ST_DEV = SampleStatus.DEVICE_ERROR

F_STROKE = int(Fault.STROKE_STALE)
F_PRESS = int(Fault.PRESSURE_STALE)
F_IMU = int(Fault.IMU_STALE)
F_TIPL = int(Fault.TIP_LEFT_STALE)
F_TIPR = int(Fault.TIP_RIGHT_STALE)
F_VALVE_ST = int(Fault.VALVE_STATUS_STALE)
F_RANGE = int(Fault.RANGE)
F_E2E = int(Fault.E2E)
F_DEVICE = int(Fault.DEVICE)
F_PL_RATE = int(Fault.PLAUSIBILITY_RATE)
F_PL_TIPS = int(Fault.PLAUSIBILITY_TIPS)
F_STUCK = int(Fault.STUCK)
F_BUS_OFF = int(Fault.BUS_OFF)
F_SEND = int(Fault.SEND_FAIL)
F_OVERRUN = int(Fault.OVERRUN)
F_GAIN = int(Fault.GAIN_CHECK)
F_PARAMS = int(Fault.PARAMS_INVALID)
F_VALVE = int(Fault.VALVE_FAULT)
F_BUS_ERR = int(Fault.BUS_ERRORS)
F_SERIAL = int(Fault.SERIAL_ERRORS)
F_NAN = int(Fault.NON_FINITE)
F_LIMIT = int(Fault.BOOM_LIMIT)
F_EXC = int(Fault.TICK_EXCEPTION)
F_MOTION = int(Fault.MOTION)
F_SPOOL = int(Fault.SPOOL)
F_TRACK = int(Fault.TRACKING)
F_OPERATOR = int(Fault.OPERATOR)
F_FOREIGN = int(Fault.FOREIGN_SENDER)
F_VALVE_ECHO = int(Fault.VALVE_ECHO)
STROKE_TOL_M = 0.005  # a stroke reading this far beyond 0 .. stroke_max_m is not the cylinder (the end-stop
#                       cushion is 5 mm): BOOM_LIMIT; the estimator clamps to the range for its divisions
STUCK_MOVE_MARGIN = 1e-4  # ob_supervisor.c OB_STUCK_MOVE_MARGIN: the stuck check's move threshold, relative margin
XT_LPF_S = 0.2  # the tip cross-check's residuals are low-passed this much: one echo (a plant, a clod) is not a lie
XT_SETTLE_TICKS = 1500  # the tip cross-check starts 1.5 s after both tips are good (crop mode's canopy-top track
#                         starts at the first reading and converges at canopy_lpf_rad_s)
XT_CONFIRM_INV = 3.0  # the tip cross-check: the opposite change d must show a third of a lie's share (1 / 3)
TS_STILL_RAD_S = 0.003  # the test stroke's gap lasts until |zeta_dot| is below this (at most 3 ts_gap_us)
TS_ZD0_MAX = 0.05  # rad/s: the coasting rate the test stroke extrapolates is clamped to this
TS_X3_WINDOW_US = 50_000  # the test stroke judges x3's sign (the pressures) over a pulse's first 50 ms
EXC_HOLD_TICKS = 100  # TICK_EXCEPTION stays red this many clean ticks after the last exception (no reset
#                       into a tick that keeps failing)

M_INIT = Mode.INIT
M_STANDBY = Mode.STANDBY
M_ACTIVE = Mode.ACTIVE
M_DEGRADED = Mode.DEGRADED
M_SAFE = Mode.SAFE
M_TEST = Mode.TEST
F_TEST = int(Fault.TEST_STROKE)
F_INST = int(Fault.INSTABILITY)
F_XCHK = int(Fault.CROSSCHECK)

# ---- the mode table -------------------------------------------------------------------------------------
# Events, in the order _decide tests them each tick (the first that holds is the tick's event), then the
# operator's requests (arm(), reset(), disarm()).
EVENTS = (
    ("CRIT", "a critical monitor is red (sensor, link, valve, motion, limits, oscillation, cross-check)"),
    ("CRIT_ACT", "a condition that is critical only while the valve is driven (tip below tip_min_m, both "
                 "tips lost or the tip cross-check red while following the terrain, loop overrun, sustained "
                 "lateness)"),
    ("WAIT", "a critical signal never received since power-up"),
    ("TEST_FAIL", "the test stroke judged a failure (TestStrokeResult)"),
    ("TEST_PASS", "the test stroke passed, no ARM pending"),
    ("TEST_PASS_ARM", "the test stroke passed with an ARM pending"),
    ("OP_LOST", "the cab terminal was seen and is silent"),
    ("DEGR", "a degrading monitor is red (pressures, one tip, tip plausibility)"),
    ("GREEN", "no monitor red"),
    ("ARM", "operator ARM, guards passed, a test stroke is due (first ARM, calibration changed)"),
    ("ARM_TESTED", "operator ARM, guards passed, a test stroke passed since power-up and calibration"),
    ("RESET", "operator RESET, guards passed (every fault clear for heal_us, fewer than reset_max resets)"),
    ("DISARM", "operator DISARM"),
)
ACTIONS = (
    ("NONE", "-"),
    ("LATCH", "latch the faults (and the test stroke's verdict) and the trip time"),
    ("START_TEST", "start the test stroke"),
    ("ENTER_ACTIVE", "prime law, reference and observers; the valve is driven from this tick"),
    ("REFUSE", "refuse the request (RefuseReason.NOT_IN_THIS_MODE)"),
    ("ARM_AFTER", "the running test stroke ends in ACTIVE when it passes"),
    ("PASS", "clear the latched faults; the test stroke counts as passed"),
    ("PASS_ACTIVE", "PASS, then ENTER_ACTIVE"),
)
(E_CRIT, E_CRIT_ACT, E_WAIT, E_TEST_FAIL, E_TEST_PASS, E_TEST_PASS_ARM, E_OP_LOST, E_DEGR, E_GREEN, E_ARM,
 E_ARM_TESTED, E_RESET, E_DISARM) = range(len(EVENTS))
A_NONE, A_LATCH, A_START_TEST, A_ENTER_ACTIVE, A_REFUSE, A_ARM_AFTER, A_PASS, A_PASS_ACTIVE = range(len(ACTIONS))
N_EVENTS = len(EVENTS)
N_ACTIONS = len(ACTIONS)


def _rows() -> tuple[tuple[int, int, int, int], ...]:
    """TRANSITIONS: (mode, event, next mode, action), every pair once (tests/test_safety_table.py)."""
    I, S, A, D, F, T = M_INIT, M_STANDBY, M_ACTIVE, M_DEGRADED, M_SAFE, M_TEST
    r: list[tuple[int, int, int, int]] = []

    def row(m: int, e: int, n: int, a: int = A_NONE) -> None:
        r.append((int(m), e, int(n), a))
    # INIT: waits for every critical signal; a real fault there latches SAFE
    for e, n, a in ((E_CRIT, F, A_LATCH), (E_CRIT_ACT, I, A_NONE), (E_WAIT, I, A_NONE), (E_TEST_FAIL, I, A_NONE),
                    (E_TEST_PASS, I, A_NONE), (E_TEST_PASS_ARM, I, A_NONE), (E_OP_LOST, S, A_NONE),
                    (E_DEGR, S, A_NONE), (E_GREEN, S, A_NONE), (E_ARM, I, A_REFUSE), (E_ARM_TESTED, I, A_REFUSE),
                    (E_RESET, I, A_REFUSE), (E_DISARM, I, A_NONE)):
        row(I, e, n, a)
    # STANDBY: nothing drives; a critical fault latches SAFE; ARM runs the test stroke when it is due
    for e, n, a in ((E_CRIT, F, A_LATCH), (E_CRIT_ACT, S, A_NONE), (E_WAIT, F, A_LATCH), (E_TEST_FAIL, S, A_NONE),
                    (E_TEST_PASS, S, A_NONE), (E_TEST_PASS_ARM, S, A_NONE), (E_OP_LOST, S, A_NONE),
                    (E_DEGR, S, A_NONE), (E_GREEN, S, A_NONE), (E_ARM, T, A_START_TEST),
                    (E_ARM_TESTED, A, A_ENTER_ACTIVE), (E_RESET, S, A_NONE), (E_DISARM, S, A_NONE)):
        row(S, e, n, a)
    # ACTIVE / DEGRADED
    for m in (A, D):
        for e, n, a in ((E_CRIT, F, A_LATCH), (E_CRIT_ACT, F, A_LATCH), (E_WAIT, F, A_LATCH),
                        (E_TEST_FAIL, m, A_NONE), (E_TEST_PASS, m, A_NONE), (E_TEST_PASS_ARM, m, A_NONE),
                        (E_OP_LOST, S, A_NONE), (E_DEGR, D, A_NONE), (E_GREEN, A, A_NONE), (E_ARM, m, A_REFUSE),
                        (E_ARM_TESTED, m, A_REFUSE), (E_RESET, m, A_REFUSE), (E_DISARM, S, A_NONE)):
            row(m, e, n, a)
    # SAFE: left only by an accepted RESET, through the test stroke
    for e in range(N_EVENTS):
        if e == E_RESET:
            row(F, e, T, A_START_TEST)
        elif e in (E_ARM, E_ARM_TESTED):
            row(F, e, F, A_REFUSE)
        else:
            row(F, e, F, A_NONE)
    # TEST: a bounded pulse each way at low authority; anything wrong (a fault, a failed verdict, the
    # operator's stop or silence) latches SAFE
    for e, n, a in ((E_CRIT, F, A_LATCH), (E_CRIT_ACT, F, A_LATCH), (E_WAIT, F, A_LATCH), (E_TEST_FAIL, F, A_LATCH),
                    (E_TEST_PASS, S, A_PASS), (E_TEST_PASS_ARM, A, A_PASS_ACTIVE), (E_OP_LOST, F, A_LATCH),
                    (E_DEGR, T, A_NONE), (E_GREEN, T, A_NONE), (E_ARM, T, A_ARM_AFTER), (E_ARM_TESTED, T, A_ARM_AFTER),
                    (E_RESET, T, A_NONE), (E_DISARM, F, A_LATCH)):
        row(T, e, n, a)
    return tuple(r)


TRANSITIONS = _rows()
N_MODES = len(Mode)
MODE_NEXT = tuple(tuple(next(n for m2, e2, n, _a in TRANSITIONS if m2 == m and e2 == e) for e in range(N_EVENTS))
                  for m in range(N_MODES))
MODE_ACTION = tuple(tuple(next(a for m2, e2, _n, a in TRANSITIONS if m2 == m and e2 == e) for e in range(N_EVENTS))
                    for m in range(N_MODES))


def table_markdown() -> str:
    """The transition table as docs/safety.md prints it (between its BEGIN/END TRANSITIONS markers)."""
    out = ["| mode | event | next mode | action |", "|---|---|---|---|"]
    for m, e, n, a in TRANSITIONS:
        out.append(f"| {Mode(m).name} | {EVENTS[e][0]} | {Mode(n).name} | {ACTIONS[a][0]} |")
    out += ["", "| event | meaning |", "|---|---|"]
    out += [f"| {n} | {d} |" for n, d in EVENTS]
    out += ["", "| action | meaning |", "|---|---|"]
    out += [f"| {n} | {d} |" for n, d in ACTIONS]
    return "\n".join(out) + "\n"


class StuckMonitor:
    """Identical fresh values for longer than the window while the valve is commanded."""

    __slots__ = ("last_count", "last_value", "since_us")

    def __init__(self) -> None:
        self.last_count = -1
        self.last_value = math.nan
        self.since_us = 0

    def update(self, s: Sample, now_us: int, commanded: bool) -> int:
        """Return the time (us) the value has been frozen while commanded."""
        c = s.count
        if c != self.last_count:
            v = s.value
            if v != self.last_value or not commanded:
                self.since_us = now_us
            self.last_value = v
            self.last_count = c
        elif not commanded:
            self.since_us = now_us
        age = (now_us - self.since_us) & U32
        if age > AGE_CAP_US:  # held, so the modular age never wraps
            self.since_us = (now_us - AGE_CAP_US) & U32
            age = AGE_CAP_US
        return age


class Freshness:
    """Staleness of one sample, held until a new sample arrives (count or t_us changes): a sample that
    went stale stays stale however long the 32-bit clock runs (its modular age would wrap after ~71 min).
    The last count and t_us are kept as raw values in an array (holding the int objects would keep the
    HAL's previous ones alive across its update: a per-tick allocation peak)."""

    __slots__ = ("seen", "stale")

    def __init__(self) -> None:
        self.seen = array("q", [-1, -1])
        self.stale = False

    def bits(self, s: Sample, now_us: int, timeout_us: int, stale_bit: int) -> int:
        """Fault bits of one sample: ``stale_bit`` if never received or older than its timeout, else the bit
        of a bad status (range, E2E, device), else 0."""
        seen = self.seen
        if s.count != seen[0] or s.t_us != seen[1]:
            seen[0] = s.count
            seen[1] = s.t_us
            self.stale = False
        # signed modular age (a sample stamped ahead of now is not stale), without a call in the tick
        if not self.stale and timeout_us < ((now_us - s.t_us) & U32) < 0x80000000:
            self.stale = True
        st = s.status
        if st == _ST_NO or self.stale:
            return stale_bit
        if st != _ST_OK:
            return _status_bit(st)
        return 0


class RateMonitor:
    """Leaky count of a growing counter: score = score * decay + increments; trips above the limit."""

    __slots__ = ("last", "score", "decay", "limit")

    def __init__(self, tau_s: float, limit: float) -> None:
        self.last = -1
        self.score = 0.0
        self.decay = math.exp(-H_S / tau_s)
        self.limit = limit

    def update(self, count: int) -> bool:
        if self.last < 0:
            self.last = count
        inc = (count - self.last) & U32  # the counters are uint32 on a target: modular
        self.last = count
        self.score = self.score * self.decay + inc
        return self.score >= self.limit


class Supervisor:
    __slots__ = (
        "mode", "faults", "latched", "crit", "degr", "both_tips_lost", "params_ok", "gain_ok",
        "to_stroke", "to_press", "to_imu", "to_tip", "to_valve",
        "zeta_max", "beta_max", "tip_min", "zd_max", "pl_rate_tol", "pl_tips_tol", "pl_window",
        "stuck_window", "stuck_u", "p_max", "pl_rate_since", "pl_tips_since", "slope_slow", "slope_a",
        "st_stroke", "st_rate", "st_roll", "st_pa", "st_pb",
        "fr_stroke", "fr_roll", "fr_rate", "fr_spool", "fr_pa", "fr_pb", "fr_tipl", "fr_tipr",
        "rm_send", "rm_err", "rm_crc", "rm_e2e", "rm_over", "overrun_max", "overrun_flag", "overrun_cycles",
        "u_prev", "terrain", "press_bad", "tipl_bad", "tipr_bad", "seen_all", "trip_us", "arm_reason",
        "exc_hold", "exceptions", "stroke_lo", "stroke_hi",
        "u_sent", "x1d_prev", "spool_meas", "spool_fresh", "spool_model", "spool_a", "spool_tol", "dir_min",
        "dir_tol", "fast_k", "fast_tol", "mon_window", "track_max", "track_window", "spool_since",
        "dir_since", "fast_since", "track_since", "peak_spool_err", "peak_dir_us", "peak_track_err", "u_max",
        "spool_res", "spool_res_a", "dir_open", "dir_a", "dir_settle", "active_us", "track_on",
        "press_lost", "press_ok_since", "press_settle", "to_op", "fr_op", "op_lost",
        "sk_ref", "sk_lo", "sk_hi", "sk_since", "sk_move", "sk_swing", "sk_time", "peak_stuck_swing",
        "crit_act", "timing_bad", "waiting", "cfg_bad", "refuse", "green_since", "heal_us", "resets", "reset_max",
        "test_ok", "enter_active", "machine_expect", "machine_seen", "machine_bound", "half_span", "g1_mid", "zd_per_v",
        "ts_result", "ts_goal_active", "ts_t0", "ts_u", "ts_phase", "ts_z0", "ts_zs", "ts_x30", "ts_x3_hi",
        "ts_x3_lo", "ts_zmax", "ts_zmin", "ts_resp_ok", "ts_cap", "ts_exp", "ts_spool_n",
        "ts_u_v", "ts_settle", "ts_pulse", "ts_gap", "ts_gain_lo", "ts_gain_hi", "ts_resp", "ts_zeta_max",
        "ts_still", "ts_x3_tol", "ts_dz", "ts_tp", "ts_ucmd", "ts_sp_max", "ts_zd0",
        "osc_amp", "osc_growth", "osc_half_max", "osc_sign", "osc_since", "osc_peak", "osc_prev", "osc_rail",
        "osc_n", "late_tick", "late_max", "late_a", "late_share", "late_flag", "peak_late_share",
        # cross-checks (issue 23 items 8, 9): check_tips_cross, check_imu_cross
        "xt_tol", "xt_a", "xt_f", "xt_on", "xt_n", "xt_red", "xt_cs", "xt_ds", "xt_ch", "xt_dh", "xt_side", "peak_xt_lie",
        "xt_csc", "xt_dsc",
        "xi_tol", "xi_lam", "xi_on", "xi_ok", "xi_roll", "xi_y", "peak_xi",
    )

    def __init__(self, p: dict[str, float]) -> None:
        self.mode = M_INIT
        self.faults = 0
        self.latched = 0
        self.crit = False
        self.degr = False
        self.both_tips_lost = False
        self.params_ok = True
        self.gain_ok = True
        self.terrain = False
        self.u_prev = 0.0
        self.press_bad = self.tipl_bad = self.tipr_bad = False
        self.press_lost = False  # the pressures are bad now (press_bad also covers the settle after them)
        self.press_ok_since = -1
        self.seen_all = False
        self.trip_us = 0
        self.arm_reason = ""
        self.overrun_flag = False
        self.overrun_cycles = 0
        self.exc_hold = 0
        self.exceptions = 0
        self.track_on = True  # the tracking bound applies (not to the bench's open-loop excitation law)
        self.u_sent = 0.0  # the command sent last tick, V (0 when the enable was dropped)
        self.x1d_prev = 0.0  # the reference of the last tick, rad
        self.spool_meas = 0.0
        self.spool_fresh = False
        self.op_lost = False  # a cab terminal was seen and its OPERATOR_CMD is now older than to_op
        self.crit_act = False  # red, but critical only while the valve is driven (tip clearance, tips lost)
        self.waiting = False  # a critical signal never received (INIT waits for it)
        self.timing_bad = False  # lateness or an overrun this tick (critical while driven)
        self.cfg_bad = False  # the parameter set is invalid or fails the gain interlock: ARM refused
        self.refuse = RefuseReason.NONE  # why the last ARM / RESET was refused
        self.green_since = -1  # every monitor green since (us), -1: something is red
        self.resets = 0  # accepted RESETs since power-up
        self.enter_active = False  # set by the table's ENTER_ACTIVE: the core primes law, reference, observers
        self.machine_expect = 0  # the calibration's machine_id (Core.set_machine)
        self.machine_bound = False  # no identity bound (bench, unit tests): no check
        self.machine_seen = 0
        self.ts_result = TestStrokeResult.NOT_RUN
        self.ts_goal_active = False
        self.ts_t0 = 0
        self.ts_u = 0.0  # the test stroke's command this tick, V (read by the core in TEST)
        self.ts_phase = 0
        self.configure(p)

    def configure(self, p: dict[str, float]) -> None:
        self.to_stroke = int(p["timeout_stroke_us"])
        self.to_press = int(p["timeout_pressure_us"])
        self.to_imu = int(p["timeout_imu_us"])
        self.to_tip = int(p["timeout_tip_us"])
        self.to_valve = int(p["timeout_valve_us"])
        self.to_op = int(p["timeout_operator_us"])
        self.zeta_max = p["zeta_max_rad"]
        self.beta_max = p["beta_max_rad"]
        self.tip_min = p["tip_min_m"]
        self.zd_max = p["zeta_dot_max_rad_s"]
        self.press_settle = int(p["press_settle_us"])
        self.stroke_lo = -STROKE_TOL_M
        self.stroke_hi = p["stroke_max_m"] + STROKE_TOL_M
        self.pl_rate_tol = p["plaus_rate_tol_rad_s"]
        self.pl_tips_tol = p["plaus_tips_tol_rad"]
        self.pl_window = int(p["plaus_window_us"])
        self.stuck_window = int(p["stuck_window_us"])
        self.stuck_u = p["stuck_u_min_v"]
        self.p_max = 2.0 * p["ps_pa"]  # above the relief valve: a transmitter or encoding fault, not oil
        self.pl_rate_since = -1
        self.pl_tips_since = -1
        self.slope_slow = math.nan
        self.slope_a = 1.0 - math.exp(-0.5 * H_S)  # slow ground-slope average, 0.5 rad/s
        self.st_stroke = StuckMonitor()
        self.st_rate = StuckMonitor()
        self.st_roll = StuckMonitor()
        self.st_pa = StuckMonitor()
        self.st_pb = StuckMonitor()
        self.fr_stroke = Freshness()
        self.fr_roll = Freshness()
        self.fr_rate = Freshness()
        self.fr_spool = Freshness()
        self.fr_pa = Freshness()
        self.fr_pb = Freshness()
        self.fr_tipl = Freshness()
        self.fr_tipr = Freshness()
        self.fr_op = Freshness()
        self.rm_send = RateMonitor(0.05, p["send_fail_max"])
        self.rm_err = RateMonitor(0.1, p["error_frames_max"])
        self.rm_crc = RateMonitor(0.1, p["serial_crc_max"])
        self.rm_e2e = RateMonitor(0.1, p["e2e_errors_max"])
        self.rm_over = RateMonitor(0.05, p["overrun_max_cycles"] + 0.5)
        self.overrun_max = int(p["overrun_max_cycles"])
        # motion plausibility
        self.spool_model = 0.0
        self.spool_a = 1.0 - math.exp(-H_S / p["mon_spool_tau_s"])
        self.spool_res = 0.0
        self.spool_res_a = 1.0 - math.exp(-H_S / p["mon_spool_res_tau_s"])
        self.dir_open = 0.0
        self.dir_a = 1.0 - math.exp(-H_S / p["mon_dir_tau_s"])
        self.dir_settle = int(p["mon_dir_settle_us"])
        self.active_us = 0
        self.spool_tol = p["mon_spool_tol"]
        self.dir_min = p["mon_dir_min"]
        self.dir_tol = p["mon_dir_rate_tol_rad_s"]
        self.fast_k = p["mon_fast_rad_s"]
        self.fast_tol = p["mon_fast_tol_rad_s"]
        self.mon_window = int(p["mon_window_us"])
        self.track_max = p["track_err_max_rad"]
        self.track_window = int(p["track_window_us"])
        self.spool_since = self.dir_since = self.fast_since = self.track_since = -1
        self.peak_spool_err = 0.0  # diagnostics: the largest residuals seen (docs/safety.md margins)
        self.peak_dir_us = 0
        self.peak_track_err = 0.0
        self.sk_ref = self.sk_lo = self.sk_hi = 0.0  # the stuck check's anchor: spool there, model range since
        self.sk_since = -1
        # with a 0.01 % margin: the reported spool is DBC-quantized, so a move of exactly mon_stuck_move happens, and
        # binary32 and binary64 would decide it differently (host_tools/dev/state_equiv.py found it)
        self.sk_move = p["mon_stuck_move"] * (1.0 + STUCK_MOVE_MARGIN)
        self.sk_swing = p["mon_stuck_swing"]
        self.sk_time = int(p["mon_stuck_us"])
        self.peak_stuck_swing = 0.0  # diagnostics: the largest two-way swing judged (docs/safety.md margins)
        self.u_max = p["u_max_v"]
        # resets and the test stroke (docs/safety.md 4.6); a new parameter set is a calibration change: the
        # next ARM runs the test stroke again
        self.heal_us = int(p["heal_us"])
        self.reset_max = int(p["reset_max"])
        self.test_ok = False
        self.ts_u_v = p["ts_u_v"]
        self.ts_settle = int(p["ts_settle_us"])
        self.ts_pulse = int(p["ts_pulse_us"])
        self.ts_gap = int(p["ts_gap_us"])
        self.ts_gain_lo = p["ts_gain_lo"]
        self.ts_gain_hi = p["ts_gain_hi"]
        self.ts_resp = int(p["ts_resp_us"])
        self.ts_zeta_max = p["ts_zeta_max_rad"]
        self.ts_still = p["ts_still_rad"]
        self.half_span = p["half_span_m"]
        # the joint rate the calibration predicts per volt: valve flow k_u u sqrt(dP) (k_u = theta4 / theta5,
        # eq. 14: theta4 = beta_e k_u / I_P, theta5 = beta_e / I_P) at dP = Ps / 2, over the mean piston area
        # (eq. 6-9), divided by g1 (eq. 2, 5) at mid-stroke
        a_m = 0.5 * (p["a1_m2"] + p["a2_m2"])
        self.zd_per_v = p["theta4"] / p["theta5"] * math.sqrt(0.5 * p["ps_pa"]) / a_m
        self.g1_mid = 0.0  # set by the core (Estimator.kinematics at stroke_at_l20_m) in set_params
        # x3's response to a pulse must exceed this to judge its sign (1 % of Ps on the piston: eq. 12)
        self.ts_x3_tol = 0.01 * p["ps_pa"] * p["a1_m2"] / p["i_p_kgm2"]
        self.ts_z0 = self.ts_zs = self.ts_x30 = self.ts_x3_hi = self.ts_x3_lo = 0.0
        self.ts_zmax = self.ts_zmin = self.ts_cap = self.ts_exp = self.ts_dz = 0.0
        self.ts_resp_ok = False
        self.ts_spool_n = 0
        self.ts_tp = 0
        self.ts_ucmd = 0.0
        self.ts_sp_max = 0.0
        self.ts_zd0 = 0.0
        # instability: half-cycles of the tracking error, and the share of late ticks
        self.osc_amp = p["osc_rate_rad_s"]
        self.osc_growth = p["osc_growth"]
        self.osc_half_max = int(p["osc_half_max_us"])
        self.osc_sign = 0
        self.osc_since = 0
        self.osc_peak = self.osc_prev = 0.0
        self.osc_rail = False
        self.osc_n = 0
        self.late_tick = int(p["late_tick_us"])
        self.late_max = p["late_share_max"]
        self.late_a = 1.0 - math.exp(-1000.0 / p["late_window_us"])  # one tick of the share's average
        self.late_share = 0.0
        self.late_flag = False
        self.peak_late_share = 0.0  # diagnostics
        # cross-checks (issue 23 items 8, 9; docs/safety.md 4.9)
        self.xt_tol = p["xchk_tip_tol_m"]
        self.xt_a = H_S / p["xchk_tip_tau_s"]
        self.xt_f = H_S / XT_LPF_S
        self.xt_on = self.xt_red = False
        self.xt_n = 0
        self.xt_cs = self.xt_ds = self.xt_ch = self.xt_dh = 0.0
        self.xt_csc = self.xt_dsc = 0.0  # the compensation terms of xt_cs, xt_ds (Kahan, as ob_supervisor.c)
        self.xt_side = 0  # the tip the last CROSSCHECK named: -1 left, +1 right
        self.peak_xt_lie = 0.0  # diagnostics: the largest one-sided lie seen (docs/safety.md margins)
        self.xi_tol = p["xchk_imu_tol_rad"]
        self.xi_lam = math.exp(-H_S / p["xchk_imu_tau_s"])
        self.xi_on = self.xi_ok = False
        self.xi_roll = self.xi_y = 0.0
        self.peak_xi = 0.0  # diagnostics: the largest |roll - integrated gyro| residual

    def note_lateness(self, late_us: int) -> None:
        """Called by the app for a tick that started ``late_us`` late (App.run_realtime reports every tick at
        least LATE_REPORT_US late): it counts as late beyond late_tick_us. check_inputs averages the share of
        late ticks over late_window_us; above late_share_max: INSTABILITY (sustained lateness, not one long
        overrun)."""
        if late_us > self.late_tick:
            self.late_flag = True

    def check_oscillation(self, zd: float, now_us: int, active: bool) -> bool:
        """A limit cycle at the valve's rails or a growing oscillation of the joint rate ``zd`` (what the valve
        drives; the boom's absolute angle moves far less, the pendulum takes it): half-cycles between sign
        changes beyond osc_rate / 4 (hysteresis); one counts when the command was at either rail (0.9 u_max)
        in it and its peak exceeds osc_rate_rad_s / 2, or its peak exceeds osc_rate_rad_s and grew by
        osc_growth over the last one; three in a row, each shorter than osc_half_max: True (1.5 periods:
        within two)."""
        err = zd
        if not active:
            self.osc_sign = 0
            self.osc_n = 0
            return False
        h = 0.25 * self.osc_amp
        s = 1 if err > h else (-1 if err < -h else 0)
        ae = err if err >= 0.0 else -err
        # the command at either rail in the half-cycle: a runaway's drives the motion, a delay's limit cycle (a late
        # sensor, late ticks) lags it by up to half a period, so the rail is hit against the motion (matrix
        # imu_delay_40ms: u +-10 V in anti-phase with zeta_dot)
        us = (self.u_sent if self.u_sent >= 0.0 else -self.u_sent) if s != 0 else 0.0
        if s != 0 and s != self.osc_sign:
            if self.osc_sign != 0:  # a half-cycle ended: judge it
                d = (now_us - self.osc_since) & U32
                pk = self.osc_peak
                # at the rail half the rate counts: a bang-bang cycle's amplitude is what the valve can give
                bad = d <= self.osc_half_max and ((self.osc_rail and pk > 0.5 * self.osc_amp) or (
                    pk > self.osc_amp and self.osc_prev > 0.0 and pk > self.osc_growth * self.osc_prev))
                self.osc_n = self.osc_n + 1 if bad else 0
                self.osc_prev = pk
            self.osc_sign = s
            self.osc_since = now_us
            self.osc_peak = ae
            self.osc_rail = us >= 0.9 * self.u_max
        elif s == self.osc_sign and s != 0:
            if ae > self.osc_peak:
                self.osc_peak = ae
            if us >= 0.9 * self.u_max:
                self.osc_rail = True
            if ((now_us - self.osc_since) & U32) > self.osc_half_max:  # too slow to be an oscillation
                self.osc_n = 0
        return self.osc_n >= 3

    def note_overrun(self, missed_cycles: int = 1) -> None:
        """Called by the app when a tick deadline was missed by missed_cycles periods."""
        self.overrun_cycles = (self.overrun_cycles + missed_cycles) & U32
        if missed_cycles >= self.overrun_max:
            self.overrun_flag = True

    # -- step 2 of the tick ----------------------------------------------------------------------
    def check_inputs(self, inp: Inputs, now_us: int) -> None:
        f = 0
        crit = False
        degr = False
        # critical signals: stroke, IMU (angle + rate), valve status
        vb = self.fr_spool.bits(inp.valve_spool, now_us, self.to_valve, F_VALVE_ST)
        self.spool_fresh = vb == 0
        self.spool_meas = inp.valve_spool.value
        c = (self.fr_stroke.bits(inp.stroke_m, now_us, self.to_stroke, F_STROKE)
             | self.fr_roll.bits(inp.imu_roll_rad, now_us, self.to_imu, F_IMU)
             | self.fr_rate.bits(inp.imu_rate_rad_s, now_us, self.to_imu, F_IMU)
             | vb)
        # a critical signal never received is what INIT waits for (WAIT); once seen, its loss is critical
        wait = (inp.stroke_m.status == _ST_NO or inp.imu_roll_rad.status == _ST_NO
                or inp.imu_rate_rad_s.status == _ST_NO or inp.valve_spool.status == _ST_NO)
        self.waiting = wait
        if c:
            f |= c
            if not wait:
                crit = True
        sv = inp.stroke_m.value
        if sv < self.stroke_lo or sv > self.stroke_hi:  # beyond the cylinder (a good frame, wrong reading)
            f |= F_LIMIT
            crit = True
        # pressures (degrading); a reading above p_max is out of range even inside the DBC's span
        # (on the raw reading, not offset-corrected: p_max = 2 Ps is far beyond any transducer offset)
        pa = self.fr_pa.bits(inp.p_a_pa, now_us, self.to_press, F_PRESS)
        if not pa and inp.p_a_pa.value > self.p_max:
            pa = F_RANGE
        pbb = self.fr_pb.bits(inp.p_b_pa, now_us, self.to_press, F_PRESS)
        if not pbb and inp.p_b_pa.value > self.p_max:
            pbb = F_RANGE
        f |= pa | pbb
        pb = (pa | pbb) != 0
        # tips (degrading)
        b = self.fr_tipl.bits(inp.tip_left_m, now_us, self.to_tip, F_TIPL)
        tl = b != 0
        f |= b
        b = self.fr_tipr.bits(inp.tip_right_m, now_us, self.to_tip, F_TIPR)
        tr = b != 0
        f |= b
        # cab terminal (OPERATOR_CMD): watched once one was seen (a bench or SIL core armed in-process has
        # none); silent beyond to_op or its last frame refused -> OPERATOR: arm and reset are refused,
        # and a silent terminal takes ACTIVE/DEGRADED to STANDBY (_decide): no motion without a working
        # operator stop. Neither critical nor degrading: the machine itself is healthy.
        op = inp.op_request
        self.op_lost = False
        if op.status != _ST_NO:
            if self.fr_op.bits(op, now_us, self.to_op, F_OPERATOR):
                f |= F_OPERATOR
                self.op_lost = self.fr_op.stale
        # stuck (identical fresh values while the valve is commanded)
        cmd = abs(self.u_prev) > self.stuck_u
        w = self.stuck_window
        # IMU: angle and rate both frozen, whether or not the valve moves (a live EKF roll and a gyro at
        # 2^-26 rad/s per LSB never repeat for 30 ms; a frozen IMU at rest must not go unnoticed)
        imu_on = not wait  # nothing to freeze before the first sample
        imu_frozen = self.st_rate.update(inp.imu_rate_rad_s, now_us, imu_on) > w
        imu_frozen = self.st_roll.update(inp.imu_roll_rad, now_us, imu_on) > w and imu_frozen
        if self.st_stroke.update(inp.stroke_m, now_us, cmd) > w or imu_frozen:
            f |= F_STUCK
            crit = True
        self.xi_ok = (c & F_IMU) == 0 and not wait  # the IMU cross-check runs on fresh, good samples
        if self.st_pa.update(inp.p_a_pa, now_us, cmd) > w or self.st_pb.update(inp.p_b_pa, now_us, cmd) > w:
            f |= F_STUCK
            pb = True
        # link health
        lk = inp.link
        self.machine_seen = lk.machine_id
        if lk.bus_off:
            f |= F_BUS_OFF
            crit = True
        if lk.valve_fault:
            f |= F_VALVE
            crit = True
        # one commander (hal/hal.py, hal/valve.py): another node sends our identifiers, or the valve's
        # command echo / enable disagrees with what we sent beyond its bound
        if lk.foreign_sender:
            f |= F_FOREIGN
            crit = True
        if lk.valve_echo_fault:
            f |= F_VALVE_ECHO
            crit = True
        if self.rm_send.update(lk.send_failures):
            f |= F_SEND
            crit = True
        if self.rm_err.update(lk.error_frames):
            f |= F_BUS_ERR
            crit = True
        if self.rm_crc.update(lk.serial_crc_errors):
            f |= F_SERIAL
            crit = True
        if self.rm_e2e.update(lk.e2e_errors):
            f |= F_E2E
            crit = True
        # sustained lateness: the share of late ticks (note_lateness), one step of its average per tick
        sh = self.late_share + self.late_a * ((1.0 if self.late_flag else 0.0) - self.late_share)
        self.late_flag = False
        self.late_share = sh
        if sh > self.peak_late_share:
            self.peak_late_share = sh
        # loop timing (lateness, overruns) is critical while the valve is driven; in INIT/STANDBY a stall
        # (start-up, a loaded host) refuses ARM and stops the watchdog service but latches nothing
        tact = False
        if sh > self.late_max:
            f |= F_INST
            tact = True
        if self.rm_over.update(self.overrun_cycles) or self.overrun_flag:
            self.overrun_flag = False
            f |= F_OVERRUN
            tact = True
        self.timing_bad = tact
        if self.exc_hold > 0:
            self.exc_hold -= 1
            f |= F_EXC
            crit = True
        # a bad parameter set is a configuration fault, not a machine fault: ARM refused (CALIBRATION) and
        # the watchdog not serviced, but no latch (set_params is refused while the valve is driven)
        self.cfg_bad = not (self.params_ok and self.gain_ok)
        if not self.params_ok:
            f |= F_PARAMS
        if not self.gain_ok:
            f |= F_GAIN
        # pressures back: stay on the pressure-free law for press_settle while the observers converge (not
        # at start-up, INIT: no observer ran on them, and the E2E state machine holds back the first frame)
        if pb:
            self.press_lost = True
        elif self.press_lost:
            self.press_lost = False
            self.press_ok_since = now_us if self.mode != M_INIT else -1
        settling = False
        if not pb and self.press_ok_since >= 0:
            if ((now_us - self.press_ok_since) & U32) < self.press_settle:  # modular age
                settling = True
            else:
                self.press_ok_since = -1  # settled: no age is kept that could wrap
        if pb or settling:
            degr = True
        if tl or tr:
            degr = True
        self.press_bad = pb or settling
        self.tipl_bad = tl
        self.tipr_bad = tr
        self.both_tips_lost = tl and tr
        self.faults = f
        self.crit = crit
        self.degr = degr

    # -- after estimation: NaN, limits, plausibility, then the mode ------------------------------
    def check_estimates(self, est: Estimator, now_us: int) -> None:
        f = self.faults
        crit = self.crit
        cact = False
        b = est.beta
        x3 = est.x3
        zd = est.zeta_dot
        if not (math.isfinite(b) and math.isfinite(est.beta_dot) and math.isfinite(x3) and math.isfinite(zd)):
            f |= F_NAN
            crit = True
        else:
            if abs(est.zeta) > self.zeta_max or abs(b) > self.beta_max:
                f |= F_LIMIT
                crit = True
            tm = self.tip_min
            # the clearance: the reading itself, or in crop mode the farthest echo (estimation.EchoWindow)
            if tm > 0.0 and ((not self.tipl_bad and est.clear_l < tm) or (not self.tipr_bad and est.clear_r < tm)):
                f |= F_LIMIT
                cact = True
            # stroke-derived rate beyond what the cylinder can do: the sensor jumped
            if abs(zd) > self.zd_max:
                f |= F_PL_RATE
                crit = True
            # gyro vs differentiated IMU roll, persisting for the window
            if abs(est.roll_rate_diff) > self.pl_rate_tol:
                if self.pl_rate_since < 0:
                    self.pl_rate_since = now_us & U32
                age = (now_us - self.pl_rate_since) & U32
                if age > AGE_CAP_US:
                    self.pl_rate_since = (now_us - AGE_CAP_US) & U32
                if age >= self.pl_window:
                    f |= F_PL_RATE
                    crit = True
            else:
                self.pl_rate_since = -1
            # tips vs roll: the ground slope (beta - boom-to-ground angle) must not jump
            if not (self.tipl_bad or self.tipr_bad):
                gs = est.ground_slope
                if self.slope_slow != self.slope_slow:  # NaN: first use
                    self.slope_slow = gs
                self.slope_slow += self.slope_a * (gs - self.slope_slow)
                if abs(gs - self.slope_slow) > self.pl_tips_tol:
                    if self.pl_tips_since < 0:
                        self.pl_tips_since = now_us & U32
                    age = (now_us - self.pl_tips_since) & U32
                    if age > AGE_CAP_US:
                        self.pl_tips_since = (now_us - AGE_CAP_US) & U32
                    if age >= self.pl_window:
                        f |= F_PL_TIPS
                        self.degr = True
                else:
                    self.pl_tips_since = -1
            else:
                self.pl_tips_since = -1
            if self.check_imu_cross(est, self.xi_ok):
                f |= F_XCHK
                crit = True
            # one ultrasonic against the other, IMU roll, stroke and the linkage: critical while the tips steer
            if self.check_tips_cross(est):
                f |= F_XCHK
                if self.terrain:
                    cact = True
                else:
                    self.degr = True
        if self.both_tips_lost and self.terrain:
            cact = True
        if self.timing_bad:
            cact = True
        m = self.check_motion(est.zeta_dot, est.beta - self.x1d_prev, now_us)
        if m:
            f |= m
            crit = True
        if self.check_oscillation(est.zeta_dot, now_us, self.mode == M_ACTIVE or self.mode == M_DEGRADED):
            f |= F_INST
            crit = True
        self.faults = f
        self.crit = crit
        self.crit_act = cact
        if f:  # the healing timer of a RESET: every monitor green since
            self.green_since = -1
        elif self.green_since < 0:
            self.green_since = now_us
        elif ((now_us - self.green_since) & U32) > AGE_CAP_US:  # held, so the modular age never wraps
            self.green_since = (now_us - AGE_CAP_US) & U32
        ev = -1
        if self.mode == M_TEST:
            ev = self.test_stroke(est, now_us)
        self._decide(now_us, ev)

    def check_imu_cross(self, est: Estimator, ok: bool) -> bool:
        """IMU single-channel faults (issue 23 item 9): the EKF roll's change against the integrated gyro,
        y = leak(sum(h vartheta_dot) - (vartheta - vartheta_prev)), leak exp(-h / xchk_imu_tau_s), with the
        estimator's offset- and bias-corrected channels (the gyro less the tracked bias, gyro_bias_tau_s). Both
        see the same pendulum angle, so y stays at noise plus what the bias tracker has not yet absorbed; a
        frozen roll (y -> the roll's motion), a frozen gyro (its value minus the true rate, integrated), a scale
        error k (y -> (1 - k) times the roll's motion over tau), a bias step or a roll drift faster than the
        tracker (b tau) take |y| beyond xchk_imu_tol_rad. Restarted while the IMU is stale or bad."""
        th = est.vartheta
        if not ok:
            self.xi_on = False
            self.xi_y = 0.0
            return False
        if not self.xi_on:
            self.xi_on = True
            self.xi_roll = th
            self.xi_y = 0.0
            return False
        y = self.xi_lam * (self.xi_y + H_S * est.vartheta_dot - (th - self.xi_roll))
        self.xi_roll = th
        self.xi_y = y
        ay = y if y >= 0.0 else -y
        if ay > self.peak_xi:
            self.peak_xi = ay
        return ay > self.xi_tol

    def check_tips_cross(self, est: Estimator) -> bool:
        """A tip reading against the other, IMU roll, stroke and the linkage (issue 23 item 8).

        Each tip's ground height relative to the joint P: q_r = s sin(beta) - h_r, q_l = -s sin(beta) - h_l
        (beta = zeta + vartheta, eq. 1-3; the boom's own rotation cancels, so the loop's motion is not in
        them). Terrain moves them together (c = (q_r + q_l) / 2: chassis heave, the main lift, a canopy, a
        bench's targets in phase) or oppositely (d = (q_r - q_l) / 2: the ground slope under the boom); a lie
        e on one sensor moves both by e / 2, with the same sign (right) or opposite signs (left). Each is taken
        against its memory (a first-order low-pass, xchk_tip_tau_s) and low-passed (XT_LPF_S). c is the quiet
        one (heave: 0.1 m on the paddy); d carries the ground slope times the half span, which on a long boom
        can hide most of a lie's share, so d need only confirm a third of it: the lie the pair shows,
        2 min(|c|, 3 |d|), beyond xchk_tip_tol_m is CROSSCHECK. Restarted while a tip is lost."""
        if self.mode == M_SAFE or (self.mode == M_STANDBY and self.op_lost):
            # the core asks the main lift to raise the boom (core._lift): both tips move by our own command,
            # so the memory restarts; a lie it found stays red (nothing can show it gone: RESET is refused
            # until a power cycle)
            self.xt_on = False
            return self.xt_red
        if self.tipl_bad or self.tipr_bad:
            self.xt_on = False
            self.xt_red = False
            return False
        sb = self.half_span * math.sin(est.beta)
        hl = est.tip_l
        hr = est.tip_r
        c = -0.5 * (hl + hr)
        d = sb - 0.5 * (hr - hl)
        if not self.xt_on:
            self.xt_on = True
            self.xt_n = 0
        if self.xt_n < XT_SETTLE_TICKS:  # the tips' estimates settle first (crop mode's canopy-top low-pass)
            self.xt_n += 1
            self.xt_cs = c
            self.xt_ds = d
            self.xt_ch = self.xt_dh = 0.0
            self.xt_csc = self.xt_dsc = 0.0
            return False
        a = self.xt_a
        # the memories move by h / xchk_tip_tau_s (3e-5) of a mm-sized residual: below half an ulp of a ~0.6 m
        # height in binary32, so summed compensated (Kahan) in both cores
        y = a * (c - self.xt_cs) - self.xt_csc
        t = self.xt_cs + y
        self.xt_csc = (t - self.xt_cs) - y
        self.xt_cs = t
        y = a * (d - self.xt_ds) - self.xt_dsc
        t = self.xt_ds + y
        self.xt_dsc = (t - self.xt_ds) - y
        self.xt_ds = t
        fa = self.xt_f
        ch = self.xt_ch + fa * ((c - self.xt_cs) - self.xt_ch)
        dh = self.xt_dh + fa * ((d - self.xt_ds) - self.xt_dh)
        self.xt_ch = ch
        self.xt_dh = dh
        ac = ch if ch >= 0.0 else -ch
        ad = (dh if dh >= 0.0 else -dh) * XT_CONFIRM_INV
        lie = 2.0 * (ac if ac < ad else ad)
        if lie > self.peak_xt_lie:
            self.peak_xt_lie = lie
        red = lie > self.xt_tol
        if red:
            self.xt_side = 1 if (ch >= 0.0) == (dh >= 0.0) else -1
        self.xt_red = red
        return red

    def check_motion(self, zd: float, err: float, now_us: int) -> int:
        """Motion plausibility (issue 12 item 2); returns the fault bits (SPOOL, MOTION, TRACKING).

        Inputs: ``u_sent`` (the command sent last tick, 0 when disabled), the reported spool, the
        joint rate ``zd`` and the tracking error. Plain first-order lags and persistence timers:

        - SPOOL: the spool model ``m`` (u_sent / u_max through ``mon_spool_tau_s``); the residual
          (reported spool - m) low-passed (``mon_spool_res_tau_s``); |residual| > ``mon_spool_tol``.
        - SPOOL, stuck: the reported spool within ``mon_stuck_move`` of where it was for ``mon_stuck_us``
          while the model ``m`` went more than ``mon_stuck_swing`` beyond it on both sides since.
        - MOTION, direction: the sustained opening ``o`` (u_sent / u_max through ``mon_dir_tau_s``);
          |o| > ``mon_dir_min`` and ``zd`` of the other sign beyond ``mon_dir_rate_tol_rad_s``; from
          ``mon_dir_settle_us`` after arming on.
        - MOTION, too fast: |zd| > ``mon_fast_rad_s`` * |m| + ``mon_fast_tol_rad_s``.
        - each of the above must persist ``mon_window_us``; TRACKING: |err| > ``track_err_max_rad`` for
          ``track_window_us``, only while ACTIVE/DEGRADED.

        Times are uint32 us with modular ages held at AGE_CAP_US (as in the C core, firmware/c).
        """
        f = 0
        uf = self.u_sent / self.u_max
        m = self.spool_model + self.spool_a * (uf - self.spool_model)
        self.spool_model = m
        o = self.dir_open + self.dir_a * (uf - self.dir_open)
        self.dir_open = o
        w = self.mon_window
        active = self.mode == M_ACTIVE or self.mode == M_DEGRADED
        if active:
            if self.active_us <= self.dir_settle:  # bounded: counts only up to the settle time
                self.active_us += 1000
        else:
            self.active_us = 0
        # reported spool vs the model
        if self.spool_fresh:
            r = self.spool_res + self.spool_res_a * (self.spool_meas - m - self.spool_res)
            self.spool_res = r
            if r < 0.0:
                r = -r
            if r > self.peak_spool_err:
                self.peak_spool_err = r
            if r > self.spool_tol:
                if self.spool_since < 0:
                    self.spool_since = now_us
                d = (now_us - self.spool_since) & U32
                if d > AGE_CAP_US:  # held, so the modular age never wraps
                    self.spool_since = (now_us - AGE_CAP_US) & U32
                if d >= w:
                    f |= F_SPOOL
            else:
                self.spool_since = -1
        else:
            self.spool_since = -1
        # the reported spool stays put while the model moves: a spool frozen near null, where the command
        # swings less than the residual's tolerance (valve_spool_frozen_pe30_s2: over 1 s by the residual alone)
        if self.spool_fresh:
            sp = self.spool_meas
            ds = sp - self.sk_ref
            if self.sk_since < 0 or ds > self.sk_move or ds < -self.sk_move:
                self.sk_ref = sp
                self.sk_lo = self.sk_hi = m
                self.sk_since = now_us
            else:
                if m < self.sk_lo:
                    self.sk_lo = m
                if m > self.sk_hi:
                    self.sk_hi = m
                d = (now_us - self.sk_since) & U32
                if d > AGE_CAP_US:
                    self.sk_since = (now_us - AGE_CAP_US) & U32
                    d = AGE_CAP_US
                if d >= self.sk_time:
                    # both ways: a lagging model converging on a fast (or saturated) spool is one-sided
                    sw = self.sk_hi - self.sk_ref
                    if self.sk_ref - self.sk_lo < sw:
                        sw = self.sk_ref - self.sk_lo
                    if sw > self.peak_stuck_swing:
                        self.peak_stuck_swing = sw
                    if sw > self.sk_swing:
                        f |= F_SPOOL
        else:
            self.sk_since = -1
        # joint rate against the sustained opening
        dm = self.dir_min
        dt = self.dir_tol
        if active and self.active_us > self.dir_settle and ((o > dm and zd < -dt) or (o < -dm and zd > dt)):
            if self.dir_since < 0:
                self.dir_since = now_us
            d = (now_us - self.dir_since) & U32
            if d > AGE_CAP_US:
                self.dir_since = (now_us - AGE_CAP_US) & U32
                d = AGE_CAP_US
            if d > self.peak_dir_us:
                self.peak_dir_us = d
            if d >= w:
                f |= F_MOTION
        else:
            self.dir_since = -1
        # faster than the opening allows
        azd = zd if zd >= 0.0 else -zd
        am = m if m >= 0.0 else -m
        if azd > self.fast_k * am + self.fast_tol:
            if self.fast_since < 0:
                self.fast_since = now_us
            d = (now_us - self.fast_since) & U32
            if d > AGE_CAP_US:
                self.fast_since = (now_us - AGE_CAP_US) & U32
            if d >= w:
                f |= F_MOTION
        else:
            self.fast_since = -1
        # tracking-error bound
        if active and self.track_on:
            ae = err if err >= 0.0 else -err
            if ae > self.peak_track_err:
                self.peak_track_err = ae
            if ae > self.track_max:
                if self.track_since < 0:
                    self.track_since = now_us
                d = (now_us - self.track_since) & U32
                if d > AGE_CAP_US:
                    self.track_since = (now_us - AGE_CAP_US) & U32
                if d >= self.track_window:
                    f |= F_TRACK
            else:
                self.track_since = -1
        else:
            self.track_since = -1
        return f

    def _decide(self, now_us: int, test_ev: int = -1) -> None:
        """The tick's event (the first that holds, EVENTS order), then the table."""
        if self.crit:
            e = E_CRIT
        elif self.crit_act:
            e = E_CRIT_ACT
        elif self.waiting:
            e = E_WAIT
        elif test_ev >= 0:
            e = test_ev
        elif self.op_lost:
            e = E_OP_LOST
        elif self.degr:
            e = E_DEGR
        else:
            e = E_GREEN
        self.apply(e, now_us)

    def apply(self, e: int, now_us: int) -> bool:
        """One row of TRANSITIONS: the mode and the action for event ``e`` in this mode; False: refused."""
        m = self.mode
        a = MODE_ACTION[m][e]
        if a == A_REFUSE:
            self.refuse = RefuseReason.NOT_IN_THIS_MODE
            return False
        if a == A_LATCH:
            if m == M_TEST:
                self._test_verdict_on_abort()
                self.faults |= F_TEST
            self.latched |= self.faults
            self.trip_us = now_us
        elif a == A_START_TEST:
            self._test_start(now_us, e == E_ARM)
        elif a == A_ENTER_ACTIVE:
            self.enter_active = True
        elif a == A_ARM_AFTER:
            self.ts_goal_active = True
        elif a == A_PASS or a == A_PASS_ACTIVE:
            self.latched = 0
            self.test_ok = True
            self.ts_result = TestStrokeResult.PASSED
            if a == A_PASS_ACTIVE:
                self.enter_active = True
        self.mode = MODE_NEXT[m][e]
        return True

    def watchdog_ok(self) -> bool:
        """May the external watchdog be serviced after this tick: STANDBY, ACTIVE, DEGRADED or TEST with no
        critical monitor red and a valid parameter set; never in INIT or SAFE. The service only resumes
        after SAFE through an accepted RESET (TEST), so the hardware cannot re-power a valve the supervisor
        de-energised while its fault is still there."""
        m = self.mode
        return ((m == M_STANDBY or m == M_ACTIVE or m == M_DEGRADED or m == M_TEST) and not self.crit
                and not self.cfg_bad and not self.timing_bad)

    # -- the supervised test stroke (issue 23 item 2) -------------------------------------------------------
    def _test_start(self, now_us: int, goal_active: bool) -> None:
        self.ts_result = TestStrokeResult.RUNNING
        self.ts_goal_active = goal_active
        self.ts_t0 = now_us
        self.ts_phase = 0
        self.ts_u = 0.0
        self.ts_spool_n = 0
        self.ts_zs = -1e9  # the joint angle at the start: taken in the first TEST tick (test_stroke)

    def _test_verdict_on_abort(self) -> None:
        """The test ended by a fault or an operator stop: name the cause from the monitor that fired."""
        if self.ts_result != TestStrokeResult.RUNNING:
            return
        f = self.faults
        if f & F_SPOOL:
            sp = self.spool_meas
            self.ts_result = TestStrokeResult.HARD_OVER if (sp > 0.5 or sp < -0.5) else TestStrokeResult.NO_RESPONSE
        elif f & F_MOTION:
            self.ts_result = TestStrokeResult.HARD_OVER
        else:
            self.ts_result = TestStrokeResult.ABORTED

    def test_stroke(self, est: Estimator, now_us: int) -> int:
        """One TEST tick: sets ts_u (the core sends it) and returns E_TEST_FAIL, E_TEST_PASS(_ARM) or -1.

        Settle (u = 0, enabled): spool or joint moving -> HARD_OVER. Then a pulse of +ts_u_v, a gap, a pulse
        of -ts_u_v, a gap (ts_gap_us, longer until the joint is still, at most 3 ts_gap_us); each pulse judged
        at the end of its gap against the travel the calibration
        predicts (zd_per_v: valve gain theta4 / theta5, eq. 14, over the piston area and g1): the joint the
        wrong way -> INVERTED_STROKE when x3 (eq. 12, the pressures) answered the right way, else
        INVERTED_GAIN; under ts_gain_lo of the prediction -> NO_RESPONSE; not ts_gain_lo of it within
        ts_resp_us -> SLOW; the spool echo under half the command -> NO_RESPONSE; beyond ts_gain_hi times it, or beyond the travel cap -> HARD_OVER. The cap:
        ts_zeta_max_rad and half the tips' clearance above tip_min_m over half_span_m, so the stroke
        cannot take a tip below tip_min_m."""
        z = est.zeta
        x3 = est.x3
        if self.ts_zs < -1e8:  # first tick: the start angle and the travel cap from the tips' clearance
            self.ts_zs = z
            cap = self.ts_zeta_max
            if not (self.tipl_bad or self.tipr_bad) and self.tip_min > 0.0:
                # the clearance, as the tip limit sees it (crop mode: the farthest echo, estimation.EchoWindow)
                lo = est.clear_l if est.clear_l < est.clear_r else est.clear_r
                c2 = 0.5 * (lo - self.tip_min) / self.half_span
                if c2 < cap:
                    cap = c2
            if cap < 0.0:
                cap = 0.0
            self.ts_cap = cap
            g1 = self.g1_mid if self.g1_mid > 1e-3 else 1e-3
            ex = self.zd_per_v * self.ts_u_v / g1 * (self.ts_pulse * 1e-6)
            uc = self.ts_u_v
            if ex > 0.4 * cap:  # a lower command keeps the predicted travel within 0.4 of the cap
                uc = uc * (0.4 * cap / ex)
                ex = 0.4 * cap
            self.ts_ucmd = uc
            self.ts_exp = ex
        t = (now_us - self.ts_t0) & U32
        st = self.ts_settle
        pu = self.ts_pulse
        gp = self.ts_gap
        dz = z - self.ts_zs
        adz = dz if dz >= 0.0 else -dz
        fail = TestStrokeResult.NOT_RUN
        if adz > self.ts_cap:
            fail = TestStrokeResult.HARD_OVER
        ph = self.ts_phase
        if ph == 0:  # settle at u = 0
            self.ts_u = 0.0
            sp = self.spool_meas
            if self.spool_fresh and (sp > 0.3 or sp < -0.3):
                self.ts_spool_n += 1
                if self.ts_spool_n >= 5:
                    fail = TestStrokeResult.HARD_OVER
            else:
                self.ts_spool_n = 0
            if adz > self.ts_still:
                fail = TestStrokeResult.HARD_OVER
            if t >= st:
                self._pulse_start(z, x3, est.zeta_dot, 1, now_us)
        elif ph == 1 or ph == 3:  # a pulse
            d = 1.0 if ph == 1 else -1.0
            self.ts_u = d * self.ts_ucmd
            t_in = (now_us - self.ts_tp) & U32
            self._pulse_track(z, x3, d, t_in)
            if t_in >= pu:
                self.ts_phase = ph + 1
                self.ts_u = 0.0
        else:  # a gap until the joint is still (a heavy boom coasts on), then the pulse before it is judged
            d = 1.0 if ph == 2 else -1.0
            self.ts_u = 0.0
            t_in = (now_us - self.ts_tp) & U32
            self._pulse_track(z, x3, d, t_in)
            zd = est.zeta_dot
            still = -TS_STILL_RAD_S < zd < TS_STILL_RAD_S
            if t_in >= pu + gp and (still or t_in >= pu + 3 * gp):
                fail = self._pulse_judge(d)
                if fail == TestStrokeResult.NOT_RUN:
                    if ph == 2:
                        self._pulse_start(z, x3, est.zeta_dot, 3, now_us)
                    else:
                        return E_TEST_PASS_ARM if self.ts_goal_active else E_TEST_PASS
        if fail != TestStrokeResult.NOT_RUN:
            self.ts_result = fail
            self.ts_u = 0.0
            return E_TEST_FAIL
        return -1

    def _pulse_start(self, z: float, x3: float, zd: float, phase: int, now_us: int) -> None:
        self.ts_phase = phase
        self.ts_tp = now_us
        # a boom still coasting from the last pulse (the lab's 28 m boom, a leaking seal): its travel is
        # judged against the straight continuation of that motion
        self.ts_zd0 = zd if -TS_ZD0_MAX < zd < TS_ZD0_MAX else (TS_ZD0_MAX if zd > 0.0 else -TS_ZD0_MAX)
        self.ts_z0 = z
        self.ts_x30 = x3
        self.ts_x3_hi = self.ts_x3_lo = 0.0
        self.ts_zmax = self.ts_zmin = 0.0
        self.ts_sp_max = 0.0
        self.ts_resp_ok = False

    def _pulse_track(self, z: float, x3: float, d: float, t_in: int) -> None:
        """Travel (signed with the pulse) and x3's excursion since the pulse started; the response time."""
        v = d * (z - self.ts_z0 - self.ts_zd0 * (t_in * 1e-6))
        if v > self.ts_zmax:
            self.ts_zmax = v
        if v < self.ts_zmin:
            self.ts_zmin = v
        self.ts_dz = v
        if t_in <= TS_X3_WINDOW_US:  # the pressures' first answer, before the load's own motion feeds back
            x = d * (x3 - self.ts_x30)
            if x > self.ts_x3_hi:
                self.ts_x3_hi = x
            if x < self.ts_x3_lo:
                self.ts_x3_lo = x
        if self.spool_fresh:
            sp = d * self.spool_meas
            if sp > self.ts_sp_max:
                self.ts_sp_max = sp
        if not self.ts_resp_ok and t_in <= self.ts_resp and v >= self.ts_gain_lo * self.ts_exp:
            self.ts_resp_ok = True

    def _pulse_judge(self, d: float) -> int:
        e = self.ts_exp
        lo = self.ts_gain_lo * e
        if self.ts_sp_max < 0.5 * self.ts_ucmd / self.u_max:  # the spool echo did not follow: nothing else counts
            return TestStrokeResult.NO_RESPONSE
        if self.ts_zmin < -lo and -self.ts_zmin > self.ts_zmax:  # the joint went the other way
            if not self.press_bad and self.ts_x3_hi > self.ts_x3_tol and self.ts_x3_hi > -self.ts_x3_lo:
                return TestStrokeResult.INVERTED_STROKE  # the pressures answered the command: the reading lies
            return TestStrokeResult.INVERTED_GAIN
        if self.ts_zmax < lo:
            return TestStrokeResult.NO_RESPONSE
        if self.ts_zmax > self.ts_gain_hi * e:
            return TestStrokeResult.HARD_OVER
        if not self.ts_resp_ok:
            return TestStrokeResult.SLOW
        return TestStrokeResult.NOT_RUN

    def note_nonfinite(self, now_us: int) -> None:
        """A computed quantity (e.g. u) went non-finite after the checks: trip at once."""
        self.faults |= F_NAN
        self.crit = True
        if self.mode != M_SAFE:
            self.apply(E_CRIT, now_us)

    def note_exception(self, now_us: int) -> None:
        """An exception escaped the tick (called by the app's handler): latch SAFE at once (any mode)."""
        self.exceptions = (self.exceptions + 1) & U32
        self.exc_hold = EXC_HOLD_TICKS
        self.faults |= F_EXC
        self.crit = True
        if self.mode != M_SAFE:
            self.apply(E_CRIT, now_us)

    # -- operator requests (in the tick, after the monitors ran) ---------------------------------------------
    def arm(self, now_us: int = 0) -> bool:
        """STANDBY -> TEST (first ARM, calibration changed) or ACTIVE; in TEST the stroke then ends in ACTIVE.
        Refused with the reason in ``refuse`` and ``arm_reason``."""
        m = self.mode
        if m == M_STANDBY:
            why = RefuseReason.NONE
            if self.cfg_bad:
                why = RefuseReason.CALIBRATION
            elif self.faults:
                why = RefuseReason.FAULT_PRESENT
            elif self.crit_act:
                why = RefuseReason.MONITORS_NOT_GREEN
            elif self.machine_bound and self.machine_seen != self.machine_expect:
                why = RefuseReason.MACHINE_MISMATCH
            if why != RefuseReason.NONE:
                self.refuse = why
                self.arm_reason = self._why_text("arm", why)
                return False
        ok = self.apply(E_ARM_TESTED if self.test_ok else E_ARM, now_us)
        if not ok:
            self.arm_reason = f"arm refused: mode is {Mode(self.mode).name}"
            return False
        self.refuse = RefuseReason.NONE
        self.arm_reason = ""
        return True

    def reset(self, now_us: int = 0) -> bool:
        """SAFE -> TEST (the test stroke; it ends in STANDBY, or ACTIVE if ARM is pressed meanwhile) when every
        monitor has been green for heal_us and fewer than reset_max resets were accepted."""
        m = self.mode
        if m != M_SAFE:  # STANDBY, TEST: nothing to reset (accepted); INIT, ACTIVE, DEGRADED: refused
            ok = self.apply(E_RESET, now_us)
            if not ok:
                self.arm_reason = f"reset refused: mode is {Mode(m).name}"
            return ok
        why = RefuseReason.NONE
        if self.faults:
            why = RefuseReason.FAULT_PRESENT
        elif self.green_since < 0 or ((now_us - self.green_since) & U32) < self.heal_us:
            why = RefuseReason.HEALING
        elif self.resets >= self.reset_max:
            why = RefuseReason.RESET_LIMIT
        elif self.machine_bound and self.machine_seen != self.machine_expect:
            why = RefuseReason.MACHINE_MISMATCH
        if why != RefuseReason.NONE:
            self.refuse = why
            self.arm_reason = self._why_text("reset", why)
            return False
        self.resets += 1
        self.refuse = RefuseReason.NONE
        self.arm_reason = ""
        return self.apply(E_RESET, now_us)

    def disarm(self, now_us: int = 0) -> None:
        self.apply(E_DISARM, now_us)

    def _why_text(self, what: str, why: int) -> str:
        if why == RefuseReason.FAULT_PRESENT:
            return f"{what} refused: faults {Fault(self.faults)!r}"
        if why == RefuseReason.HEALING:
            return f"{what} refused: every monitor must be green for {self.heal_us / 1000:.0f} ms first (HEALING)"
        if why == RefuseReason.RESET_LIMIT:
            return f"{what} refused: {self.resets} resets since power-up (reset_max {self.reset_max}): power-cycle"
        if why == RefuseReason.MACHINE_MISMATCH:
            return (f"{what} refused: the calibration is for machine_id {self.machine_expect}, the machine reports "
                    f"{self.machine_seen} (0: no NODE_INFO yet)")
        return f"{what} refused: {RefuseReason(why).name}"


def _status_bit(st: int) -> int:
    if st == _ST_RANGE:
        return F_RANGE
    if st == _ST_E2E:
        return F_E2E
    return F_DEVICE


DOC_BEGIN = "<!-- BEGIN TRANSITIONS (python -m firmware.supervisor --write docs/safety.md) -->"
DOC_END = "<!-- END TRANSITIONS -->"


def docs_with_table(text: str) -> str:
    """``text`` (docs/safety.md) with the part between DOC_BEGIN and DOC_END replaced by table_markdown()."""
    from firmware.files import marked_span
    i, j = marked_span(text, DOC_BEGIN, DOC_END)
    return text[:i] + "\n" + table_markdown() + text[j:]


def main(argv: list[str] | None = None) -> int:
    import argparse
    import sys
    ap = argparse.ArgumentParser(description="the supervisor's transition table")
    ap.add_argument("--table", action="store_true", help="print it (markdown)")
    ap.add_argument("--write", metavar="MD", help="rewrite it into MD between its BEGIN/END TRANSITIONS markers")
    ap.add_argument("--check", metavar="MD", help="exit 1 when MD's copy is stale")
    a = ap.parse_args(argv)
    if a.write or a.check:
        path = a.write or a.check
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        new = docs_with_table(text)
        if a.check:
            if new != text:
                print(f"{path}: the transition table is stale: run python -m firmware.supervisor --write {path}",
                      file=sys.stderr)
                return 1
            return 0
        from firmware.files import atomic_write_text
        atomic_write_text(path, new)
        return 0
    sys.stdout.write(table_markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
