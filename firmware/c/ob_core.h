/* openboom controller core, C99 single precision: the same 1 ms tick as firmware/core.py.
 *
 * Parts, order and names follow the Python modules one to one (estimation.py, reference.py,
 * observers.py, adapt.py, laws.py, excitelaw.py, supervisor.py, core.py); see those for the equations and the
 * paper's equation numbers. All state lives in caller-owned structs (no malloc, no static mutable data:
 * several cores can run side by side); loops have fixed counts; no recursion, no VLAs; every division
 * is guarded by construction (parameter ranges, clamps). Types: float, int16/32, uint16/32, bool only
 * (C28x: 16-bit char). Time: a uint32_t microsecond counter, every difference modular (ob_sdiff_us).
 */
#ifndef OB_CORE_H
#define OB_CORE_H

#include <stdbool.h>
#include <stdint.h>

#include "ob_fmath.h"
#include "ob_modes.h"
#include "ob_params.h"
#include "ob_records.h"

#define OB_H_S 1e-3f         /* the core's fixed period, s (firmware/core.py H_S) */
#define OB_VALVE_LIN_V 0.01f /* deadband compensation linear inside |u| < this */
#define OB_G1_MIN_M 1e-3f    /* floor of g1 (estimation.py G1_MIN_M) */
#define OB_STROKE_TOL_M 0.005f  /* supervisor.py STROKE_TOL_M: beyond 0 .. stroke_max_m by this: BOOM_LIMIT */
#define OB_EXC_HOLD_TICKS 100u  /* supervisor.py EXC_HOLD_TICKS: TICK_EXCEPTION red this many clean ticks */
#define OB_TS_STILL_RAD_S 0.003f  /* supervisor.py TS_STILL_RAD_S: the test stroke's gap ends when the joint is still */
#define OB_TS_ZD0_MAX 0.05f /* supervisor.py TS_ZD0_MAX: the coasting rate the test stroke extrapolates, clamped */
#define OB_TS_X3_WINDOW_US 50000u /* supervisor.py TS_X3_WINDOW_US: x3's sign judged over a pulse's first 50 ms */
#define OB_XT_LPF_S 0.2f /* supervisor.py XT_LPF_S: the tip cross-check's residuals are low-passed this much */
#define OB_XT_SETTLE_TICKS 1500u /* supervisor.py XT_SETTLE_TICKS: the tip cross-check starts 1.5 s after both tips are good */
#define OB_XT_CONFIRM_INV 3.0f /* supervisor.py XT_CONFIRM_INV: d must confirm a third of a lie's share */
/* monitors hold at most this age, so an age never wraps the 32-bit clock (~17 min) */
#define OB_AGE_CAP_US ((uint32_t)1000000000UL)

/* reference kinds (firmware/reference.py) */
#define OB_REF_HOLD 0
#define OB_REF_SINE 1
#define OB_REF_STEP 2
#define OB_REF_CHIRP 3
#define OB_REF_TERRAIN 4

/* excite kinds (firmware/excitelaw.py) */
#define OB_EXC_PRBS 0
#define OB_EXC_CHIRP 1
#define OB_EXC_RAMP 2

/* arm/reset refusal reasons (core.arm_reason() text is formed by the caller) */
#define OB_WHY_NONE 0
#define OB_WHY_MODE 1         /* arm refused: mode is ... */
#define OB_WHY_FAULTS 2       /* arm refused: faults ... */
#define OB_WHY_RESET_FAULTS 3 /* reset refused: faults ... */
#define OB_WHY_PARAMS 4       /* arm refused: invalid parameters */
#define OB_WHY_GAIN 5         /* arm refused: eq. 29 Lambda not positive definite */
#define OB_WHY_NONCE_ARM 6    /* arm refused: operator nonce not the current one (nonce.py) */
#define OB_WHY_NONCE_RESET 7  /* reset refused: operator nonce not the current one */
#define OB_WHY_REFUSE 8       /* arm/reset refused: sup.refuse (OB_REFUSE_*) says why */

/* ---- linkage.py ------------------------------------------------------------------------------- */
typedef struct {
    float l_pq_m, l_pr_m, l20_m, stroke_at_l20_m, a_pp_m2, two_a_m2, lqlr_m2, cos_zeta0, sin_zeta0, zeta0_rad;
} ob_linkage_t;

/* ---- estimation.py ---------------------------------------------------------------------------- */
/* SVF2 state kept as the tracking error e = u - y (small) and yd, not y itself: the same filter, but
 * float32 keeps the derivative's precision where y + h yd on a large y would round the increment away */
typedef struct {
    float w2h, den, h, e, yd, u_last;
} ob_svf2_t;

/* estimation.py EchoWindow: the last n readings of one ultrasonic, their nearest and farthest */
#define OB_ECHO_MAX 16
typedef struct {
    float buf[OB_ECHO_MAX];
    int16_t n, k, fill, nk;
    uint32_t count;
    bool primed; /* a reading seen (Python's count = -1 before the first) */
    float near, far, a, top;
    bool top_primed;
} ob_echo_t;

/* estimation.py Limits: designed ranges of the inputs and states (docs/ranges.md), from the parameters */
typedef struct {
    float th, rate, zd, bd, p, x3, tip, bias; /* the saturations */
    float g1, rv, f31, c32, f33, m3;          /* what follows from them */
} ob_limits_t;

typedef struct {
    /* parameters (derived once in configure) */
    ob_linkage_t lk;
    ob_limits_t lim; /* every input saturated to it at entry */
    float smax; /* stroke_max_m: the stroke is clamped to 0 .. smax */
    float a1, a2, v01, v02, ps, pr, inv_ip, tip_off_l, tip_off_r, imu_off, gyro_off, p_off_a, p_off_b, inv_span;
    float bias_a; /* gyro-bias tracker step h / gyro_bias_tau_s (0: off) */
    ob_svf2_t svf_l2, svf_roll, svf_gyro;
    /* outputs */
    float l2, x_l, zeta, zeta_dot, g1, dg1, vartheta, vartheta_dot, vartheta_ddot, beta, beta_dot, p1, p2, x3,
        f31_pos, f31_neg, c32, f33, tip_l, tip_r, ground_angle, ground_slope, roll_rate_diff;
    bool primed;
    float gyro_bias;
    /* crop mode (canopy_mode 1): the tips' echo windows, the clearance the tip check uses */
    ob_echo_t echo_l, echo_r;
    float clear_l, clear_r, half_span;
    bool crop;
} ob_estimator_t;

/* ---- reference.py ----------------------------------------------------------------------------- */
typedef struct {
    float w, c0, c1, c2, x, v, a, j;
} ob_prefilter3_t;

typedef struct {
    int16_t kind;
    float amp, w, phase;
    uint32_t t0_us;
    float offset, f0, f1, dur;
    ob_prefilter3_t pf;
    float lpf_a, slope_lpf, r_max, r0, r1, r2, r3;
    bool primed;
} ob_reference_t;

/* ---- observers.py ----------------------------------------------------------------------------- */
typedef struct {
    int16_t kind;
    float a1, a2, a3, a4, a5, b1;
    int16_t n_iter;
    float w1, w2, d1_max, d2_max;
    float y2_lim, y3_lim, z2_lim; /* designed ranges of z0, z3, z2 (observers.py configure) */
    float z0, z1, z2, z3, z4, m2, m3, d1, d1dot, d2;
    bool enabled;
} ob_observers_t;

/* ---- adapt.py -------------------------------------------------------------------------------- */
typedef struct {
    float gamma, nu2, a_max, a4, a5, th4n, th5n, th4, th5;
    int16_t mode; /* adapt_mode: OB_ADAPT_COMMON, OB_ADAPT_THETA4, OB_ADAPT_BOTH */
} ob_adapt_t;

/* ---- excitelaw.py ----------------------------------------------------------------------------- */
typedef struct {
    int16_t kind;
    float kp, amp, u_lim, hold, s0, s1, s2, s3;
    int32_t n_steps, settle, run, bit_ticks, taper;
    uint16_t lfsr, seed_state;
    float bit, f, f_mul, phase;
    float f_lo, phase_lo, g; /* chirp: f and phase as compensated sums, f grows by g = f_mul - 1 */
    int32_t k;
    bool done;
    float u_exc, f0;
} ob_excite_t;

/* ---- laws.py: one struct for every law (Law + Backstepping/RFC/VFPI/Excite fields) ----------------- */
typedef struct {
    int16_t name; /* OB_LAW_* */
    bool uses_observers, uses_pressures, with_obs;
    float m2, u_max, th1, th2, th3, th4, th5, th6, c_sf, k1, k2, k3;
    bool zeta_f32;
    /* VFPI; integ, e, u_unsat, integ_max also hold FLC-i/RFC-i's integral of z1 (integral, wi) */
    float kp, ki, kf;
    bool pend_ff;
    float integ, e, u_unsat, integ_max;
    bool integral;
    float wi;
    /* excite (bench) */
    ob_excite_t ex;
} ob_law_t;

/* ---- supervisor.py ---------------------------------------------------------------------------- */
typedef struct {
    uint32_t last_count;
    float last_value;
    uint32_t since_us;
    bool primed;
} ob_stuck_t;

typedef struct {
    uint32_t last;
    float score, decay, limit;
    bool primed;
} ob_ratemon_t;

typedef struct { /* a sample's staleness, held until a new sample arrives (wrap-proof) */
    uint32_t count, t_us;
    bool stale, primed;
} ob_fresh_t;

typedef struct {
    uint16_t mode;
    uint32_t faults, latched;
    bool crit, degr, both_tips_lost, params_ok, gain_ok;
    uint32_t to_stroke, to_press, to_imu, to_tip, to_valve;
    float zeta_max, beta_max, tip_min, zd_max, pl_rate_tol, pl_tips_tol;
    uint32_t pl_window, stuck_window;
    float stuck_u, p_max;
    uint32_t pl_rate_since, pl_tips_since;
    bool pl_rate_on, pl_tips_on;
    float slope_slow, slope_a;
    bool slope_primed;
    ob_stuck_t st_stroke, st_rate, st_roll, st_pa, st_pb;
    ob_fresh_t fr_stroke, fr_roll, fr_rate, fr_spool, fr_pa, fr_pb, fr_tipl, fr_tipr;
    ob_ratemon_t rm_send, rm_err, rm_crc, rm_e2e, rm_over;
    uint32_t overrun_max;
    bool overrun_flag;
    uint32_t overrun_cycles;
    float u_prev;
    bool terrain, press_bad, tipl_bad, tipr_bad;
    uint32_t trip_us;
    int16_t arm_reason; /* OB_WHY_* */
    uint32_t exc_hold, exceptions;
    float stroke_lo, stroke_hi;
    /* motion plausibility (check_motion); *_on: the persistence timer runs (Python's since >= 0) */
    float u_sent, x1d_prev, spool_meas;
    bool spool_fresh;
    float spool_model, spool_a, spool_tol, dir_min, dir_tol, fast_k, fast_tol;
    uint32_t mon_window;
    float track_max;
    uint32_t track_window;
    uint32_t spool_since, dir_since, fast_since, track_since;
    bool spool_on, dir_on, fast_on, track_tmr_on;
    float peak_spool_err;
    uint32_t peak_dir_us;
    float peak_track_err, u_max;
    float spool_res, spool_res_a, dir_open, dir_a;
    uint32_t dir_settle, active_us;
    bool track_on; /* the tracking bound applies (not to the bench's excitation law) */
    /* the stuck check: the reported spool at the anchor, the model's range since, the anchor's time */
    float sk_ref, sk_lo, sk_hi, sk_move, sk_swing, peak_stuck_swing;
    bool sk_on;
    uint32_t sk_since, sk_time;
    /* pressures back: DEGRADED for press_settle while the re-primed observers converge */
    bool press_lost, press_ok_on;
    uint32_t press_ok_since, press_settle;
    /* cab terminal (OPERATOR_CMD): watched once seen; op_lost: silent beyond to_op */
    uint32_t to_op;
    ob_fresh_t fr_op;
    bool op_lost;
    /* the mode table (ob_modes.h), resets and the test stroke (supervisor.py) */
    bool crit_act, timing_bad, waiting, cfg_bad, green_on, test_ok, enter_active, machine_bound;
    int16_t refuse;
    uint32_t green_since, heal_us, resets, reset_max, machine_expect, machine_seen, now_us;
    float half_span, g1_mid, zd_per_v;
    int16_t ts_result, ts_phase;
    bool ts_goal_active, ts_started, ts_resp_ok;
    uint32_t ts_t0, ts_tp, ts_spool_n, ts_settle, ts_pulse, ts_gap, ts_resp;
    float ts_u, ts_ucmd, ts_z0, ts_zs, ts_x30, ts_x3_hi, ts_x3_lo, ts_zmax, ts_zmin, ts_cap, ts_exp, ts_sp_max, ts_dz;
    /* instability: half-cycles of the joint rate (check_oscillation) and the share of late ticks */
    float osc_amp, osc_growth, osc_peak, osc_prev, late_max, late_a, late_share, peak_late_share;
    uint32_t osc_half_max, osc_since, osc_n, late_tick;
    int16_t osc_sign;
    bool osc_rail, late_flag;
    float ts_zd0, ts_u_v, ts_gain_lo, ts_gain_hi, ts_zeta_max, ts_still, ts_x3_tol;
    /* cross-checks (supervisor.py check_tips_cross, check_imu_cross; issue 23 items 8, 9) */
    float xt_tol, xt_a, xt_f, xt_cs, xt_ds, xt_ch, xt_dh, peak_xt_lie;
    bool xt_on, xt_red, xi_on, xi_ok;
    int16_t xt_side;
    uint32_t xt_n;
    float xi_tol, xi_lam, xi_roll, xi_y, peak_xi;
} ob_supervisor_t;

/* ---- core.py ---------------------------------------------------------------------------------- */
/* nonce.py: the operator nonce (freshness of ARM/RESET) */
#define OB_NONCE_WINDOW_US 2000000u /* nonce.WINDOW_US */
#define OB_NONCE_GRACE_US 300000u   /* nonce.GRACE_US */
typedef struct {
    uint32_t state, current, issued_us, prev, prev_until_us, refusals, accepted, drawn;
    bool started;
} ob_nonce_t;

typedef struct {
    ob_params_t p;
    int16_t law_name;
    ob_inputs_t inputs;   /* written by the HAL glue before every tick */
    ob_command_t command; /* read by the HAL glue after every tick */
    ob_telemetry_t telemetry;
    float u_prev, du_max, u_max, gain_min_eig, th4, th5, th6, v_null, v_db2;
    bool v_comp, m3_zeta, params_invalid;
    bool lift_on;        /* raising or holding the main lift (core.py _lift) since lift_t0_us */
    uint32_t lift_t0_us;
    int16_t param_error_index; /* first invalid parameter (struct order), -1 none */
    ob_estimator_t est;
    ob_reference_t ref;
    ob_observers_t obs;
    ob_adapt_t adapt; /* online theta4/theta5 (adapt_gain 0: off) */
    ob_supervisor_t sup;
    ob_law_t law;
    ob_law_t fallback; /* VFPI with pendulum feed-forward: DEGRADED without pressures */
    uint32_t tick_count;
    uint32_t last_now_us;
    bool obs_held; /* the observers are held while the pressures are lost */
    uint32_t op_count; /* op_request.count of the last OPERATOR_CMD acted on */
    int16_t op_prev;   /* its request code; -1: not synchronised */
    bool op_refused;   /* the last arm/reset request was refused */
    ob_nonce_t nonce;  /* the operator nonce (nonce.py) */
    uint16_t op_refuse; /* why the last ARM/RESET frame was refused (OB_REFUSE_*) */
} ob_core_t;

/* parameters */
void ob_params_defaults(ob_params_t *p);
int16_t ob_params_validate(const ob_params_t *p); /* index of the first invalid value, -1 if valid */
int16_t ob_choice(float v);                       /* params.choice: the one decoding of a choice code */
extern const ob_param_spec_t OB_PARAM_SPECS[OB_N_PARAMS];

/* linkage.py */
void ob_linkage_init(ob_linkage_t *k, float l_pq_m, float l_pr_m, float l20_m, float stroke_at_l20_m);
float ob_linkage_l2_m(const ob_linkage_t *k, float stroke_m);
float ob_linkage_cos_angle(const ob_linkage_t *k, float l2_m);
float ob_linkage_zeta_rad(const ob_linkage_t *k, float x_l_m, float *cos_angle, float *sin_angle);
float ob_linkage_g1_m_rad(const ob_linkage_t *k, float sin_angle, float l2_m);
float ob_linkage_dg1_m(const ob_linkage_t *k, float cos_angle, float g1_m_rad, float l2_m);

/* estimation.py */
void ob_svf2_init(ob_svf2_t *s, float w);
void ob_svf2_reset(ob_svf2_t *s, float y);
void ob_svf2_step(ob_svf2_t *s, float u);
float ob_svf2_y(const ob_svf2_t *s);
void ob_limits_init(ob_limits_t *l, const ob_params_t *p);
void ob_estimator_init(ob_estimator_t *e, const ob_params_t *p);
void ob_estimator_configure(ob_estimator_t *e, const ob_params_t *p);
void ob_estimator_kinematics(ob_estimator_t *e, float stroke);
void ob_estimator_update(ob_estimator_t *e, const ob_inputs_t *inp);

/* reference.py */
void ob_reference_init(ob_reference_t *r, const ob_params_t *p);
void ob_reference_configure(ob_reference_t *r, const ob_params_t *p);
/* 0 ok, 1 unknown kind, 2 non-finite amplitude/frequency/offset, 3 |amplitude| + |offset| > ref_max_rad */
int16_t ob_reference_set(ob_reference_t *r, int16_t kind, float amplitude_rad, float freq_rad_s, float phase_rad,
                         uint32_t t0_us, float offset_rad, float f0_hz, float f1_hz, float duration_s);
void ob_reference_reset_to(ob_reference_t *r, float beta, float ground_slope);
void ob_reference_select(ob_reference_t *r, int16_t kind); /* OB_REF_TERRAIN or OB_REF_HOLD, bumpless */
void ob_reference_update(ob_reference_t *r, uint32_t now_us, float beta, float ground_slope, bool tips_ok);

/* observers.py */
void ob_observers_init(ob_observers_t *o, const ob_params_t *p, bool enabled);
void ob_observers_configure(ob_observers_t *o, const ob_params_t *p);
void ob_observers_reset(ob_observers_t *o, float y2, float y3);
void ob_observers_prime(ob_observers_t *o, float y2, float y3, float m2, float m3);
void ob_observers_reprime(ob_observers_t *o, float y2, float y3);
void ob_observers_correct(ob_observers_t *o, float y2, float y3);
void ob_observers_store(ob_observers_t *o, float m2, float m3);

/* adapt.py */
void ob_adapt_init(ob_adapt_t *a, const ob_params_t *p);
void ob_adapt_configure(ob_adapt_t *a, const ob_params_t *p);
void ob_adapt_reset(ob_adapt_t *a);
void ob_adapt_step(ob_adapt_t *a, float d2, float r4, float r5);

/* laws.py, excitelaw.py */
void ob_law_init(ob_law_t *l, int16_t name, const ob_params_t *p);
void ob_law_configure(ob_law_t *l, const ob_params_t *p);
void ob_law_reset(ob_law_t *l);
float ob_law_update(ob_law_t *l, const ob_estimator_t *est, const ob_reference_t *ref, const ob_observers_t *obs);
void ob_law_post(ob_law_t *l, float u_applied, bool saturated);
float ob_m2_model(const ob_estimator_t *est, float th1, float th2, float th3, float s);
float ob_m3_model(const ob_estimator_t *est, float th4, float th5, float th6, float u, bool zeta_f32);
float ob_sf(float x2, float c);
float ob_dsf(float x2, float c);
float ob_gain_check(float k1, float k2, float k3, float theta_a, float theta3, float sf_dmin, float g1_max);
float ob_gain_check_impl(float k1, float k2, float k3, float theta2, float theta3, float sf_dmin, float sf_dmax,
                         float g1);
/* 0 ok, 1 kind, 2 steps count; times in s are rounded to ticks here */
int16_t ob_excite_set_plan(ob_law_t *l, int16_t kind, float kp_v_rad, float amplitude_v, float u_limit_v,
                           float hold_rad, const float steps_rad[4], int16_t n_steps, float settle_s,
                           float duration_s, float bit_s, int32_t seed, float f0_hz, float f1_hz, float taper_s);
void ob_excite_reset(ob_law_t *l);

/* supervisor.py */
void ob_supervisor_init(ob_supervisor_t *s, const ob_params_t *p);
void ob_supervisor_configure(ob_supervisor_t *s, const ob_params_t *p);
void ob_supervisor_note_overrun(ob_supervisor_t *s, uint32_t missed_cycles);
void ob_supervisor_note_lateness(ob_supervisor_t *s, uint32_t late_us);
bool ob_supervisor_check_oscillation(ob_supervisor_t *s, float zd, uint32_t now_us, bool active);
void ob_supervisor_check_inputs(ob_supervisor_t *s, const ob_inputs_t *inp, uint32_t now_us);
void ob_supervisor_check_estimates(ob_supervisor_t *s, const ob_estimator_t *est, uint32_t now_us);
uint32_t ob_supervisor_check_motion(ob_supervisor_t *s, float zd, float err, uint32_t now_us);
void ob_supervisor_note_nonfinite(ob_supervisor_t *s, uint32_t now_us);
void ob_supervisor_note_exception(ob_supervisor_t *s, uint32_t now_us);
bool ob_supervisor_arm(ob_supervisor_t *s);
bool ob_supervisor_reset(ob_supervisor_t *s);
void ob_supervisor_disarm(ob_supervisor_t *s);
bool ob_supervisor_apply(ob_supervisor_t *s, uint16_t event, uint32_t now_us); /* one table row; false: refused */
bool ob_supervisor_watchdog_ok(const ob_supervisor_t *s);

/* nonce.py */
void ob_nonce_seed(ob_nonce_t *n, uint32_t seed);
void ob_nonce_tick(ob_nonce_t *n, uint32_t now_us);
bool ob_nonce_use(ob_nonce_t *n, uint32_t nonce, uint32_t now_us);

/* core.py */
void ob_core_init(ob_core_t *c, int16_t law); /* default parameters, hold reference */
void ob_core_seed_nonce(ob_core_t *c, uint32_t seed);
/* false: refused while ACTIVE/DEGRADED (nothing changed), or invalid set (defaults kept, ACTIVE refused),
 * or eq. 29 gain check failed */
bool ob_core_set_params(ob_core_t *c, const ob_params_t *p);
float ob_core_gain_check(ob_core_t *c, bool paper_form);
/* a reference trajectory: reference.py Reference.set's arguments (ob_reference_cfg_default: its defaults) */
typedef struct {
    int16_t kind; /* OB_REF_* */
    float amplitude_rad, freq_rad_s, phase_rad;
    uint32_t t0_us;
    float offset_rad, f0_hz, f1_hz, duration_s;
} ob_reference_cfg_t;
void ob_reference_cfg_default(ob_reference_cfg_t *r, int16_t kind);
/* 0 ok, else ob_reference_set's refusal code (nothing changed) */
int16_t ob_core_set_reference(ob_core_t *c, const ob_reference_cfg_t *r);
bool ob_core_arm(ob_core_t *c);
bool ob_core_reset(ob_core_t *c);
void ob_core_disarm(ob_core_t *c);
void ob_core_note_overrun(ob_core_t *c, uint32_t missed_cycles);
void ob_core_note_lateness(ob_core_t *c, uint32_t late_us);
void ob_core_note_exception(ob_core_t *c, uint32_t now_us);
bool ob_core_watchdog_ok(const ob_core_t *c);
void ob_core_set_machine(ob_core_t *c, uint32_t machine_id); /* bind the calibration's machine_id */
void ob_core_waive_test_stroke(ob_core_t *c);                /* in-process rigs only (core.py) */
void ob_core_operator(ob_core_t *c, uint32_t count, float request, float height_mode);
void ob_core_tick(ob_core_t *c, uint32_t now_us);

#endif
