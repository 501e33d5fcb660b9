"""CONTROLLER_PARAMS: the one table of every controller parameter (name, unit, default, lo, hi, doc).

Defaults are the 28 m lab bench (model_notes.md section 2a): theta derived from physical values with
I_P = I1 + M d^2 = 32 722 kg m^2, not the paper's printed vector (model_notes 1.2 #29).
Choices (observer kind, f32 form, ...) are coded as floats because ParamSpec is numeric; the codes are
named in the doc strings and as module constants below. They are declared ``integer`` (a fractional
value is refused on load) and decoded in one way, ``choice(p, name)``.
"""

from __future__ import annotations

import dataclasses
import math

from firmware.linkage import Linkage
from firmware.paramspec import ParamError, ParamSpec, validate

# observer kinds (param "observer")
OBS_FTDO_IMPLICIT = 0  # eq. 18 corrected, backward Euler, bounded solve (model_notes 3)
OBS_ESO = 1  # linear extended-state observer
OBS_FTDO_EXPLICIT = 2  # eq. 18 corrected, explicit Euler as the paper implies (fails at 1 ms)

# adaptation regressors (param "adapt_mode", firmware/adapt.py)
ADAPT_COMMON = 0  # one factor on theta4 and theta5 (beta_e / I_P)
ADAPT_THETA4 = 1  # theta4 only
ADAPT_BOTH = 2  # theta4 and theta5 independently

# f32 forms (params "f32_mode", "baseline_f32_mode")
F32_PAPER = 0  # f32 ~ g1 * beta_dot (eq. 13 as printed)
F32_ZETA_DOT = 1  # f32 ~ g1 * zeta_dot (model_notes finding 5, "f32 fix")

_P = ParamSpec


def _C(name: str, default: float, lo: float, hi: float, doc: str) -> ParamSpec:
    """A choice code or a count: whole numbers only (decoded by ``choice``)."""
    return ParamSpec(name, "-", default, lo, hi, doc, integer=True)


CONTROLLER_PARAMS: tuple[ParamSpec, ...] = (
    # --- model, eq. 14 (theta_n), corrected per model_notes 1.2 #29 ------------------------------
    _P("theta1", "1/s^2", 0.04365, 0.0, 1e3, "K/I_P, stiffness acting on beta (gravity M g d for the lab)"),
    _P("theta2", "1/s", 0.05472, 0.0, 1e3, "C/I_P, viscous damping on beta"),
    _P("theta3", "1/s^2", 0.003714, 0.0, 1e2, "A_f/I_P, Coulomb friction amplitude"),
    _P("theta4", "1/(kg m^2) * Pa m^3/(s V sqrt(Pa))", 2.588e-4, 1e-9, 1.0, "beta_e k_u / I_P, valve gain"),
    _P("theta5", "Pa/(kg m^2)", 2.139e4, 1.0, 1e8, "beta_e / I_P"),
    _P("theta6", "Pa/(kg m^2) m^3/(s Pa)", 2.139e-8, 0.0, 1e-3, "beta_e C_t / I_P, leakage"),
    _P("i_p_kgm2", "kg m^2", 32722.0, 1.0, 1e6, "boom inertia about P (I1 + M d^2); defines x3 = (A1 P1 - A2 P2)/I_P "
       "consistently with theta (eq. 12, model_notes #6b)"),
    _P("sf_gain_s_rad", "s/rad", 900.0, 1.0, 1e5, "friction shape Sf = (2/pi) atan(c x2) (model_notes #27)"),
    # --- linkage, eq. 1-2, 5 (Table 1) ---------------------------------------------------------
    _P("l_pq_m", "m", 0.615, 0.05, 5.0, "distance P-Q"),
    _P("l_pr_m", "m", 0.570, 0.05, 5.0, "distance P-R"),
    _P("l20_m", "m", 0.460, 0.05, 5.0, "cylinder length Q-R at zeta = 0"),
    _P("stroke_at_l20_m", "m", 0.09, 0.0, 2.0, "stroke reading at l2 = l20, i.e. the cylinder zero (zeta = 0)"),
    _P("stroke_max_m", "m", 0.18, 0.01, 2.0, "usable stroke"),
    # --- cylinder and hydraulics, eq. 6-9 -------------------------------------------------------
    _P("a1_m2", "m^2", 1.2566e-3, 1e-6, 1.0, "piston area (bore 40 mm)"),
    _P("a2_m2", "m^2", 8.765e-4, 1e-6, 1.0, "annulus area (40/22 mm)"),
    _P("v01_m3", "m^3", 153e-6, 1e-7, 1e-1, "chamber 1 volume at x_L = 0 (eq. 6)"),
    _P("v02_m3", "m^3", 119e-6, 1e-7, 1e-1, "chamber 2 volume at x_L = 0 (eq. 7)"),
    _P("ps_pa", "Pa", 10e6, 1e5, 50e6, "supply pressure"),
    _P("pr_pa", "Pa", 0.08e6, 0.0, 5e6, "return pressure"),
    _P("u_max_v", "V", 10.0, 0.1, 24.0, "valve command saturation"),
    _P("u_rate_v_s", "V/s", 5000.0, 1.0, 1e6, "valve command rate limit"),
    _P("valve_null_v", "V", 0.0, -2.0, 2.0, "valve null: the command at which the spool is hydraulically centred; "
       "added to every command sent (measured by `boom-bench zero --valve-ramp`)"),
    _P("valve_deadband_v", "V", 0.0, 0.0, 2.0, "overlap compensation: sign(u) * deadband/2 added to a nonzero "
       "command, linear inside |u| < 0.01 V so it never chatters around 0 (`boom-bench zero --valve-ramp`)"),
    # --- boom and sensors -------------------------------------------------------------------------
    _P("half_span_m", "m", 14.0, 0.5, 30.0, "distance from P to each tip sensor (lab 28 m boom)"),
    _P("tip_left_offset_m", "m", 0.0, -2.0, 2.0, "subtracted from the left ultrasonic reading"),
    _P("tip_right_offset_m", "m", 0.0, -2.0, 2.0, "subtracted from the right ultrasonic reading"),
    _P("imu_offset_rad", "rad", 0.0, -0.2, 0.2, "IMU mounting roll offset, subtracted from imu_roll"),
    _P("imu_rate_offset_rad_s", "rad/s", 0.0, -0.1, 0.1, "gyro bias, subtracted from imu_rate"),
    _P("gyro_bias_tau_s", "s", 20.0, 0.0, 1e4, "time constant of the online gyro-bias tracker (gyro minus the "
       "differentiated IMU roll, low-passed; follows drift after `zero`); 0 disables it"),
    _P("p_a_offset_pa", "Pa", 0.0, -1e6, 1e6, "subtracted from the chamber A (piston side) pressure reading; "
       "measured by `boom-bench zero --pump-off`"),
    _P("p_b_offset_pa", "Pa", 0.0, -1e6, 1e6, "subtracted from the chamber B (rod side) pressure reading; "
       "measured by `boom-bench zero --pump-off`"),
    _P("svf_rad_s", "rad/s", 200.0, 10.0, 2000.0, "state-variable filter bandwidth for zeta_dot from the stroke"),
    # --- gains, eq. 21-27 (must pass the interlock: Core.gain_check, fmath.lambda_impl) ---------------
    _P("k1", "1/s", 35.0, 0.01, 1e4, "position error gain (eq. 21); 35 with k3 = 41 (the lab's set: the old "
       "(50, 4, 30) fails the interlock)"),
    _P("k2", "1/s", 4.0, 0.01, 1e4, "velocity error gain (eq. 23)"),
    _P("k3", "1/s", 41.0, 0.01, 1e4, "pressure error gain (eq. 27); the interlock (eq. 29 with the 1/g1 of "
       "model_notes #25, over the stroke) needs k3 >= 37.8 at k1 = 35 and >= 52.1 at k1 = 50 on the lab set "
       "((50, 4, 30) gave -22.1); 41 passes and does not limit-cycle (docs/safety.md 4.4)"),
    _P("sf_dmin", "s/rad", 0.0, 0.0, 1e5, "lower bound of dSf/dx2 used in eq. 29 (0 is the safe bound)"),
    _C("f32_mode", 1.0, 0.0, 1.0, "NRCDC f32 form: 0 paper (beta_dot), 1 measured zeta_dot (our fix)"),
    _P("f32_comp", "-", 0.7, 0.0, 1.0, "fraction of the f32 term (theta5 f32, eq. 27) the laws compensate and the "
       "observer's m3 models (not in the paper). f32 is a velocity feedback through the oil: compensating more "
       "than the machine has (theta5 too high: a data-sheet bulk modulus above the real one) is negative damping, "
       "which limit-cycled NRCDC and FLC alike at ~2 Hz under +/-30 % data-sheet error; 0.7 never over-"
       "compensates a theta5 up to 1.43x the truth; the D2 observer takes the rest"),
    _C("baseline_f32_mode", 1.0, 0.0, 1.0, "FLC/RFC f32 form: 1 fix (default: the same as NRCDC, a fair "
       "baseline), 0 paper (the paper's baselines, variants flc-paper/rfc-paper)"),
    # --- integral action of the flci / rfci baselines (not in the paper) ----------------------------
    _P("int_wi_rad_s", "rad/s", 1.0, 0.0, 100.0, "flci/rfci integral corner: the virtual rate x2eq = x1d' - k1 (z1 + "
       "wi int z1) (eq. 21 with an integral of z1); a competent engineer's offset remover, well below k1 and the "
       "loop's ~3 Hz mode; 0 leaves plain FLC/RFC"),
    _P("int_max_rad", "rad", 0.035, 0.0, 0.5, "flci/rfci bound on the integral's authority |wi int z1| (2 deg as an "
       "equivalent angle offset; docs/ranges.md); anti-windup is conditional integration at the valve limit"),
    # --- observers, eq. 18 corrected ---------------------------------------------------------------
    _C("observer", 0.0, 0.0, 2.0, "0 implicit FTDO, 1 linear ESO, 2 explicit FTDO (paper, fails at 1 ms)"),
    _P("ftdo_l1", "rad/s^4", 0.5, 1e-6, 1e9, "Levant bound on |D1''|: a1,a2,a3 = 2 L1^(1/3), 1.5 L1^(1/2), 1.1 L1"),
    _P("ftdo_l2", "1/(m s^4)", 50.0, 1e-6, 1e9, "Levant bound on |D2'|: a4,a5 = 1.5 L2^(1/2), 1.1 L2"),
    _C("ftdo_paper_gains", 0.0, 0.0, 1.0, "1: use the paper's a1..a5 = 1000, 200, 150, 1000, 120"),
    _C("ftdo_newton_iter", 6.0, 1.0, 12.0, "fixed Newton iteration count of the implicit cubic solve"),
    _P("eso_w1_rad_s", "rad/s", 20.0, 0.1, 200.0, "ESO D1 observer triple pole"),
    _P("eso_w2_rad_s", "rad/s", 40.0, 0.1, 400.0, "ESO D2 observer double pole"),
    _P("d1_max", "rad/s^2", 5.0, 1e-3, 1e4, "clamp on |D1 hat|"),
    _P("adapt_gain", "1/s", 0.0, 0.0, 1e3, "NRCDC online adaptation of theta4/theta5 from the D2 estimate "
       "(firmware/adapt.py); 0 disables"),
    _P("adapt_nu", "1/(m s^3)", 5.0, 1e-3, 1e6, "adaptation normalisation: steps shrink when |r| << nu"),
    _P("adapt_max", "-", 0.5, 0.0, 0.9, "bound on the relative theta4/theta5 correction (projection)"),
    _C("adapt_mode", 0.0, 0.0, 2.0, "what the adaptation moves (firmware/adapt.py): 0 one common factor on theta4 "
       "and theta5 (beta_e / I_P; their ratio k_u stays), 1 theta4 only, 2 both independently (1 and 2 drive the "
       "f32 feed-forward towards full compensation and limit-cycled the field under data-sheet error)"),
    _P("d2_max", "1/(m s^3)", 500.0, 1e-3, 1e7, "clamp on |D2 hat|"),
    # --- VFPI baseline -----------------------------------------------------------------------------
    _P("vfpi_kp", "V/rad", 40.0, 0.0, 1e4, "VFPI proportional (paper 140 without units; model_notes #30)"),
    _P("vfpi_ki", "V/(rad s)", 8.9, 0.0, 1e4, "VFPI integral"),
    _P("vfpi_kf", "V/(rad/s)", 25.2, 0.0, 1e4, "VFPI velocity feed-forward (ideal 1/valve velocity gain)"),
    _C("vfpi_pendulum_ff", 1.0, 0.0, 1.0, "1 (default): feed-forward kf (x1d' - vartheta_dot) (model_notes 4.1); "
       "0: the paper's kf x1d' (variant vfpi-paper)"),
    # --- reference, Hypothesis 2 -----------------------------------------------------------------
    _P("ref_prefilter_rad_s", "rad/s", 30.0, 0.1, 200.0, "3rd-order prefilter triple pole (was 10: with the "
       "terrain low-pass the reference lagged the ground line by 0.33 deg Me in the field, for every controller)"),
    _P("terrain_lpf_rad_s", "rad/s", 15.0, 0.01, 100.0, "low-pass of the ground-slope estimate before the prefilter "
       "(was 2; 15 follows the 0.03-0.7 Hz ground line under the tips, tip noise 1 mm is ~0.01 deg)"),
    _P("ref_max_rad", "rad", 0.2, 0.0, 0.5, "clamp on the commanded boom angle"),
    # --- supervisor (can_and_safety 4.5) ---------------------------------------------------------
    _P("timeout_stroke_us", "us", 10_000.0, 1e3, 1e6, "stroke freshness"),
    _P("timeout_pressure_us", "us", 20_000.0, 1e3, 1e6, "pressure freshness"),
    _P("timeout_imu_us", "us", 25_000.0, 1e3, 1e6, "IMU freshness"),
    _P("timeout_tip_us", "us", 150_000.0, 1e3, 1e7, "ultrasonic tip freshness"),
    _P("timeout_valve_us", "us", 30_000.0, 1e3, 1e6, "valve status freshness"),
    _P("timeout_operator_us", "us", 300_000.0, 1e4, 1e7, "cab terminal OPERATOR_CMD freshness (3 x its 100 ms "
       "cycle); once a terminal was seen, silence beyond it takes ACTIVE/DEGRADED to STANDBY"),
    _P("zeta_max_rad", "rad", 0.20, 0.01, 1.0, "|zeta| limit (stroke range is about +-0.17 rad)"),
    _P("beta_max_rad", "rad", 0.35, 0.01, 1.5, "|beta| limit"),
    _C("canopy_mode", 0.0, 0.0, 1.0, "tip echoes (NORAC's SOIL/CROP): 0 soil, every reading is the ground; 1 crop: "
       "the terrain reference follows the canopy top as the nearest echo of each tip's last canopy_n readings sees "
       "it, and the clearance check (tip_min_m) takes the farthest (the soil where it shows between the plants, "
       "else the canopy top: never more clearance than there is)"),
    _C("canopy_n", 16.0, 1.0, 16.0, "readings per tip in the crop-mode echo window (16 at 50 Hz: 0.32 s)"),
    _C("canopy_k", 2.0, 1.0, 16.0, "crop mode: the canopy top is the mean of the k nearest echoes of the window "
       "(robust to soil seen between plants, less noisy than the nearest alone)"),
    _P("canopy_lpf_rad_s", "rad/s", 2.0, 0.1, 100.0, "crop mode: low-pass of each tip's canopy-top estimate (the "
       "softer response of a crop mode: plant-to-plant height scatter is not terrain)"),
    _P("tip_min_m", "m", 0.05, 0.0, 5.0, "tip too close to the ground below this (at least 0.05: a tip that close "
       "is touching; the monitor cannot be switched off)"),
    _P("zeta_dot_max_rad_s", "rad/s", 1.0, 0.01, 10.0, "stroke-derived |zeta_dot| beyond the cylinder's speed"),
    _P("plaus_rate_tol_rad_s", "rad/s", 0.06, 0.001, 10.0, "gyro vs differentiated IMU roll (both low-passed)"),
    _P("plaus_tips_tol_rad", "rad", 0.06, 0.001, 1.0, "tip-derived ground slope jump vs its slow average"),
    _P("plaus_window_us", "us", 30_000.0, 1e3, 1e6, "a plausibility error must persist this long"),
    _P("stuck_window_us", "us", 30_000.0, 1e3, 1e6, "identical fresh values this long while the valve is commanded"),
    _P("stuck_u_min_v", "V", 1.0, 0.0, 24.0, "the valve counts as commanded above this |u|"),
    _P("send_fail_max", "-", 3.0, 1.0, 1e4, "send failures within ~50 ms before SEND_FAIL"),
    _P("error_frames_max", "-", 10.0, 1.0, 1e4, "CAN error frames within ~100 ms before BUS_ERRORS"),
    _P("serial_crc_max", "-", 5.0, 1.0, 1e4, "IMU CRC errors within ~100 ms before SERIAL_ERRORS"),
    _P("e2e_errors_max", "-", 5.0, 1.0, 1e4, "E2E failures within ~100 ms before E2E"),
    _P("overrun_max_cycles", "-", 2.0, 1.0, 100.0, "missed cycles (one overrun, or summed over ~50 ms) before OVERRUN"),
    # --- motion plausibility (issue 12 item 2; sizes and the runs behind them in docs/safety.md 4.2) -------
    _P("mon_spool_tau_s", "s", 0.025, 0.001, 1.0, "monitor's spool model: the sent command fraction through a "
       "1st-order lag (spool 12 Hz / 0.8: ~21 ms, plus the 100 Hz status frame's mean age)"),
    _P("mon_spool_res_tau_s", "s", 0.05, 0.001, 1.0, "low-pass of (reported spool - model): removes the lab "
       "law's chatter, which the valve sees at the 2 ms VALVE_CMD cycle"),
    _P("mon_spool_tol", "-", 0.35, 0.01, 2.0, "|filtered spool residual| (fraction of full opening) before SPOOL"),
    _P("mon_stuck_move", "-", 0.02, 0.001, 0.5, "the reported spool has moved once it leaves where it was by "
       "this (fraction of full opening; 200 LSB of VALVE_STATUS SpoolActual)"),
    _P("mon_stuck_swing", "-", 0.1, 0.01, 1.0, "how far the spool model must have gone beyond the unmoved "
       "reported spool on both sides before SPOOL: a spool frozen near null, whose residual stays under "
       "mon_spool_tol"),
    _P("mon_stuck_us", "us", 100_000.0, 1e4, 1e7, "the reported spool must have stayed put this long (10 "
       "VALVE_STATUS frames, so one frame's hold never counts) before the spread is judged"),
    _P("mon_dir_tau_s", "s", 0.1, 0.001, 1.0, "the sustained opening: the sent command fraction through this lag"),
    _P("mon_dir_min", "-", 0.3, 0.01, 1.0, "sustained opening (fraction) above which the joint must move the commanded way"),
    _P("mon_dir_rate_tol_rad_s", "rad/s", 0.05, 0.001, 1.0, "joint rate against the sustained opening before MOTION"),
    _P("mon_dir_settle_us", "us", 2_000_000.0, 0.0, 1e8, "the direction check starts this long after arming "
       "(chambers coming up to pressure: the lab joint moves against a 30-60 % opening for up to 0.4 s)"),
    _P("mon_fast_rad_s", "rad/s", 0.5, 0.01, 10.0, "joint rate per unit opening the valve can give at most "
       "(field: 0.37 rad/s at full opening); MOTION when |zeta_dot| > this * |opening| + mon_fast_tol_rad_s"),
    _P("mon_fast_tol_rad_s", "rad/s", 0.2, 0.001, 10.0, "rate allowance of the too-fast check (load-driven "
       "motion: the lab reaches 0.11 rad/s beyond 0.5 |opening|)"),
    _P("mon_window_us", "us", 15_000.0, 1e3, 1e6, "a motion or spool violation must persist this long"),
    _P("track_err_max_rad", "rad", 0.04, 0.001, 1.0, "|beta - x1d| bound while ACTIVE/DEGRADED (TRACKING); "
       "normal runs peak at 0.019 rad (lab), 0.010 rad (field)"),
    _P("track_window_us", "us", 50_000.0, 1e3, 1e7, "the tracking bound must be exceeded this long"),
    _P("press_settle_us", "us", 300_000.0, 0.0, 1e7, "after the pressures return, stay DEGRADED (pressure-free "
       "law) this long while the re-primed observers converge on fresh data (issue 12 item 7)"),
    # --- resets and the supervised test stroke (issue 23 item 2; docs/safety.md 4.6) -------------------
    _P("heal_us", "us", 150_000.0, 50_000.0, 1e8, "a RESET is accepted only when every monitor has been green "
       "this long"),
    _C("reset_max", 3.0, 1.0, 5.0, "accepted RESETs per power-up; more need a power cycle (RESET_LIMIT)"),
    _P("ts_u_v", "V", 1.5, 0.2, 3.0, "test stroke: the command of each pulse (low authority; lowered so that the travel the calibration "
       "predicts stays within 0.4 of the travel cap, ts_zeta_max_rad)"),
    _P("ts_settle_us", "us", 30_000.0, 10_000.0, 200_000.0, "test stroke: enabled at u = 0 before the first pulse "
       "(a spool or stroke that moves here is HARD_OVER)"),
    _P("ts_pulse_us", "us", 100_000.0, 20_000.0, 200_000.0, "test stroke: each pulse's length"),
    _P("ts_gap_us", "us", 60_000.0, 20_000.0, 150_000.0, "test stroke: u = 0 after each pulse at least this long "
       "and until the joint is still (at most 3 times this), then that pulse is judged"),
    _P("ts_gain_lo", "-", 0.05, 0.02, 1.0, "test stroke: a pulse's joint travel below this share of the travel the "
       "calibration predicts is NO_RESPONSE"),
    _P("ts_gain_hi", "-", 6.0, 1.0, 10.0, "test stroke: above this multiple of the prediction the valve runs away "
       "(HARD_OVER)"),
    _P("ts_resp_us", "us", 150_000.0, 10_000.0, 200_000.0, "test stroke: the joint must have gone ts_gain_lo of the "
       "predicted travel this long after the pulse started (else SLOW)"),
    _P("ts_zeta_max_rad", "rad", 0.02, 0.002, 0.03, "test stroke: the joint may leave its start angle by at most "
       "this, and by at most half the measured tip clearance above tip_min_m over half_span_m (HARD_OVER)"),
    _P("ts_still_rad", "rad", 0.004, 0.0005, 0.02, "test stroke: joint motion at u = 0 (settle) beyond this is "
       "HARD_OVER"),
    # --- instability (issue 23 item 10; docs/safety.md 4.7) ----------------------------------------------
    _P("osc_rate_rad_s", "rad/s", 0.2, 0.01, 2.0, "oscillation monitor: a half-cycle of the joint rate zeta_dot "
       "counts when its peak exceeds this and the command was at the rail (0.9 u_max) of the same sign in it, "
       "or the peak grew by osc_growth over the last one; three such half-cycles in a row (1.5 periods): "
       "INSTABILITY"),
    _P("osc_growth", "-", 1.3, 1.05, 3.0, "oscillation monitor: peak ratio of consecutive half-cycles that "
       "counts as growing"),
    _P("osc_half_max_us", "us", 600_000.0, 50_000.0, 5e6, "oscillation monitor: a half-cycle longer than "
       "this is not an oscillation (the terrain's motion)"),
    _P("late_tick_us", "us", 500.0, 50.0, 50_000.0, "lateness monitor: a tick that starts this late counts as late "
       "(App.run_realtime)"),
    _P("late_share_max", "-", 0.05, 0.001, 0.5, "lateness monitor: share of late ticks (over late_window_us) "
       "above which INSTABILITY"),
    _P("late_window_us", "us", 1_000_000.0, 100_000.0, 1e7, "lateness monitor: averaging window of the share"),
    # --- cross-checks (issue 23 items 8, 9; docs/safety.md 4.9) -------------------------------------------
    _P("xchk_tip_tol_m", "m", 0.3, 0.05, 2.0, "tip cross-check: the lie one ultrasonic must show before CROSSCHECK "
       "(each tip's ground height relative to the joint P, s sin(beta) -/+ the reading, against its memory: a "
       "change on one side only; the same change on both (heave, main lift, canopy) or an opposite one (ground "
       "slope; d need only confirm a third of a lie's share). The paddy field's heave takes the nominal runs to 0.20 m"),
    _P("xchk_tip_tau_s", "s", 120.0, 2.0, 600.0, "tip cross-check: memory of the tips' ground heights (a lie "
       "growing slower than about (tol + 0.2 m) / tau, 4 mm/s, hides in it)"),
    _P("xchk_imu_tol_rad", "rad", 0.014, 0.001, 0.2, "IMU cross-check: |roll change - integrated gyro| (leaky, "
       "xchk_imu_tau_s) before CROSSCHECK: a frozen roll or gyro, a scale error, a roll or gyro drift"),
    _P("xchk_imu_tau_s", "s", 5.0, 0.5, 60.0, "IMU cross-check: leak of the roll-gyro residual (a gyro bias b "
       "settles at b tau: beyond tol / tau it is detected)"),
)

# Safety parameters (issue 23 item 6): the loosest value any file or parameter set may give (the firmware's
# hard limit) and which way is tighter (-1: smaller is safer, +1: larger is safer). A file may only tighten
# them; nothing can switch a monitor off (a tolerance beyond what its signal can reach, a window or settle
# time that never ends, tip_min_m = 0). The timing limits are what the two-process SIL over a websocket relay
# needs (tests/test_two_process.py LOOSE); a machine's file should stay at the defaults. Everything else in
# CONTROLLER_PARAMS is tunable (TUNABLE_PARAMS).
SAFETY_LIMITS: dict[str, tuple[float, int]] = {
    "timeout_stroke_us": (200_000.0, -1), "timeout_pressure_us": (200_000.0, -1), "timeout_imu_us": (250_000.0, -1),
    "timeout_tip_us": (1_000_000.0, -1), "timeout_valve_us": (300_000.0, -1), "timeout_operator_us": (1_000_000.0, -1),
    "zeta_max_rad": (0.3, -1), "beta_max_rad": (0.6, -1), "tip_min_m": (0.05, +1), "zeta_dot_max_rad_s": (2.0, -1),
    "plaus_rate_tol_rad_s": (0.3, -1), "plaus_tips_tol_rad": (0.3, -1), "plaus_window_us": (300_000.0, -1),
    "stuck_window_us": (500_000.0, -1), "stuck_u_min_v": (3.0, -1), "send_fail_max": (20.0, -1),
    "error_frames_max": (50.0, -1), "serial_crc_max": (20.0, -1), "e2e_errors_max": (20.0, -1),
    "overrun_max_cycles": (100.0, -1),
    "mon_spool_tau_s": (0.1, -1), "mon_spool_res_tau_s": (0.2, -1), "mon_spool_tol": (0.8, -1),
    "mon_stuck_move": (0.1, -1), "mon_stuck_swing": (0.5, -1), "mon_stuck_us": (1_000_000.0, -1),
    "mon_dir_tau_s": (0.3, -1), "mon_dir_min": (0.8, -1), "mon_dir_rate_tol_rad_s": (0.2, -1),
    "mon_dir_settle_us": (2_500_000.0, -1), "mon_fast_rad_s": (2.0, -1), "mon_fast_tol_rad_s": (0.5, -1),
    "mon_window_us": (300_000.0, -1), "track_err_max_rad": (0.2, -1), "track_window_us": (1_000_000.0, -1),
    "heal_us": (50_000.0, +1), "reset_max": (5.0, -1), "ts_u_v": (3.0, -1), "ts_settle_us": (10_000.0, +1),
    "ts_pulse_us": (200_000.0, -1), "ts_gap_us": (150_000.0, -1), "ts_gain_lo": (0.02, +1), "ts_gain_hi": (10.0, -1),
    "ts_resp_us": (200_000.0, -1), "ts_zeta_max_rad": (0.03, -1), "ts_still_rad": (0.02, -1),
    "osc_rate_rad_s": (0.5, -1), "osc_growth": (2.0, -1), "osc_half_max_us": (600_000.0, +1),
    "late_tick_us": (20_000.0, -1), "late_share_max": (0.2, -1), "late_window_us": (2_000_000.0, -1),
    "xchk_tip_tol_m": (0.6, -1), "xchk_tip_tau_s": (10.0, +1), "xchk_imu_tol_rad": (0.05, -1),
    "xchk_imu_tau_s": (1.0, +1),
}
CONTROLLER_PARAMS = tuple(dataclasses.replace(s, limit=SAFETY_LIMITS[s.name][0], tighter=SAFETY_LIMITS[s.name][1])
                          if s.name in SAFETY_LIMITS else s for s in CONTROLLER_PARAMS)
SAFETY_PARAMS: tuple[ParamSpec, ...] = tuple(s for s in CONTROLLER_PARAMS if s.safety)
TUNABLE_PARAMS: tuple[ParamSpec, ...] = tuple(s for s in CONTROLLER_PARAMS if not s.safety)

PARAM_TABLE: dict[str, ParamSpec] = {p.name: p for p in CONTROLLER_PARAMS}


def defaults() -> dict[str, float]:
    """The default (lab bench) parameter set."""
    return {p.name: p.default for p in CONTROLLER_PARAMS}


# the linkage triangle P-Q-R must stay this far from collinear over the usable stroke: sin(zeta + zeta0)
# >= 0.05 (2.9 deg) keeps g1 = lPQ lPR sin / l2 (eq. 5) at least ~5 % of its mid-stroke value, so the
# tick's divisions by g1 (eq. 2 inverted, eq. 23) stay bounded by construction
LINKAGE_SIN_MIN = 0.05


def check_linkage(p: dict[str, float], source: str = "") -> None:
    """Cross-check the linkage geometry (eq. 1, 5; firmware.linkage) over the usable stroke, as the plant
    side does.

    Raises ParamError naming the values: stroke_at_l20_m must lie within 0 .. stroke_max_m, and the
    cylinder length at both stroke ends must close the triangle P-Q-R with sin(angle) >= LINKAGE_SIN_MIN.
    With the stroke reading clamped to 0 .. stroke_max_m in the estimator, l2 > 0 and g1 > 0 follow for
    every input.
    """
    where = f"{source}: " if source else ""
    s20, smax = p["stroke_at_l20_m"], p["stroke_max_m"]
    if not 0.0 <= s20 <= smax:
        raise ParamError(f"{where}stroke_at_l20_m = {s20} m is outside the usable stroke 0 .. stroke_max_m = {smax} m")
    lk = Linkage.from_params(p)
    for s in (0.0, smax):
        l2 = lk.l2_m(s)
        c = lk.cos_angle(l2)
        if not (l2 > 0.0 and -1.0 < c < 1.0 and math.sqrt(1.0 - c * c) >= LINKAGE_SIN_MIN):
            raise ParamError(
                f"{where}cylinder length {l2:.4f} m at stroke {s} m (l20_m = {lk.l20_m}, stroke_at_l20_m = {s20}) "
                f"does not close the linkage l_pq_m = {lk.l_pq_m}, l_pr_m = {lk.l_pr_m} with margin (allowed "
                f"about {abs(lk.l_pq_m - lk.l_pr_m):.4f} .. {lk.l_pq_m + lk.l_pr_m:.4f} m, sin of the angle >= "
                f"{LINKAGE_SIN_MIN})")


def choice(p: dict[str, float], name: str) -> int:
    """The one decoding of a choice code or count (validated whole, so ``int`` is exact)."""
    return int(p[name])


def check(values: dict[str, object], source: str = "", limits: bool = True) -> dict[str, float]:
    """Validate against the table (defaults fill gaps), the safety parameters' hard limits (``limits``; off only
    for in-process open-loop rigs, firmware.core.Core(safety_limits=False)) and cross-check the linkage;
    raises ParamError naming key, value and range or limit."""
    p = validate(CONTROLLER_PARAMS, values, source=source, limits=limits)
    check_linkage(p, source)
    return p
