/* supervisor.py: monitors, the mode table, the test stroke (ob_supervisor.c) */
#ifndef OB_SUPERVISOR_H
#define OB_SUPERVISOR_H

#include <stdbool.h>
#include <stdint.h>

#include "ob_estimation.h"
#include "ob_modes.h"
#include "ob_params.h"
#include "ob_records.h"

#define OB_STROKE_TOL_M 0.005f  /* supervisor.py STROKE_TOL_M: beyond 0 .. stroke_max_m by this: BOOM_LIMIT */
#define OB_EXC_HOLD_TICKS 100u  /* supervisor.py EXC_HOLD_TICKS: TICK_EXCEPTION red this many clean ticks */
#define OB_STUCK_MOVE_MARGIN 1e-4f /* supervisor.py STUCK_MOVE_MARGIN: the stuck check's move threshold, relative */
#define OB_TS_STILL_RAD_S 0.003f  /* supervisor.py TS_STILL_RAD_S: the test stroke's gap ends when the joint is still */
#define OB_TS_ZD0_MAX 0.05f /* supervisor.py TS_ZD0_MAX: the coasting rate the test stroke extrapolates, clamped */
#define OB_TS_X3_WINDOW_US 50000u /* supervisor.py TS_X3_WINDOW_US: x3's sign judged over a pulse's first 50 ms */
#define OB_XT_LPF_S 0.5f /* supervisor.py XT_LPF_S: the tip cross-check's residuals are low-passed this much */
#define OB_XT_CONFIRM_INV 3.0f /* supervisor.py XT_CONFIRM_INV: d must confirm a third of a lie's share */
/* monitors hold at most this age, so an age never wraps the 32-bit clock (~17 min) */
#define OB_AGE_CAP_US ((uint32_t)1000000000UL)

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
    float xt_csc, xt_dsc; /* the compensation terms of xt_cs, xt_ds (Kahan): their steps are below half an ulp */
    bool xt_on, xt_red, xi_on, xi_ok;
    int16_t xt_side;
    float xi_tol, xi_lam, xi_roll, xi_y, peak_xi;
} ob_supervisor_t;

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

#endif
