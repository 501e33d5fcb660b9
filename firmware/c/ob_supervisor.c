/* supervisor.py: input checks, estimate checks, the mode (design.md "Safety concept", can_and_safety 4.5). */
#include "ob_supervisor.h"
#include "ob_fmath.h"

static const uint16_t MODE_NEXT[OB_N_MODES][OB_N_EVENTS] = OB_MODE_NEXT_INIT;   /* supervisor.TRANSITIONS */
static const uint16_t MODE_ACTION[OB_N_MODES][OB_N_EVENTS] = OB_MODE_ACTION_INIT;

static uint32_t age_us(uint32_t now_us, uint32_t *since_us) /* modular age, held at OB_AGE_CAP_US */
{
    uint32_t age = now_us - *since_us;
    if (age > OB_AGE_CAP_US) {
        *since_us = now_us - OB_AGE_CAP_US;
        age = OB_AGE_CAP_US;
    }
    return age;
}

/* a persistence timer: started on the first tick its condition holds, returns its age (age_us) */
static uint32_t timer_age(bool *on, uint32_t *since_us, uint32_t now_us)
{
    if (!*on) {
        *on = true;
        *since_us = now_us;
    }
    return age_us(now_us, since_us);
}

/* StuckMonitor.update: the time (us) the value has been frozen while commanded */
/* sum + x compensated: *comp carries what the binary32 sum rounded away (supervisor.py writes it inline) */
static float kahan_add(float sum, float x, float *comp)
{
    float y = x - *comp;
    float t = sum + y;
    *comp = (t - sum) - y;
    return t;
}

static uint32_t stuck_update(ob_stuck_t *m, const ob_sample_t *s, uint32_t now_us, bool commanded)
{
    uint32_t c = s->count;
    if (!m->primed || c != m->last_count) {
        float v = s->value;
        if (!m->primed || v != m->last_value || !commanded) {
            m->since_us = now_us;
        }
        m->last_value = v;
        m->last_count = c;
        m->primed = true;
    } else if (!commanded) {
        m->since_us = now_us;
    }
    return age_us(now_us, &m->since_us);
}

static void ratemon_init(ob_ratemon_t *m, float tau_s, float limit)
{
    m->primed = false;
    m->last = 0;
    m->score = 0.0f;
    m->decay = ob_expf(-OB_H_S / tau_s);
    m->limit = limit;
}

static bool ratemon_update(ob_ratemon_t *m, uint32_t count)
{
    uint32_t inc;
    if (!m->primed) {
        m->last = count;
        m->primed = true;
    }
    inc = count - m->last; /* modular */
    m->last = count;
    m->score = m->score * m->decay + (float)inc;
    return m->score >= m->limit;
}

/* _sample_bits: stale_bit if never received or older than its timeout (held stale until a new sample:
 * wrap-proof), else the bit of a bad status, else 0 */
static uint32_t sample_bits(ob_fresh_t *fr, const ob_sample_t *s, uint32_t now_us, uint32_t timeout_us,
                            uint32_t stale_bit)
{
    uint16_t st = s->status;
    if (!fr->primed || s->count != fr->count || s->t_us != fr->t_us) {
        fr->count = s->count;
        fr->t_us = s->t_us;
        fr->stale = false;
        fr->primed = true;
    }
    if (!fr->stale && ob_sdiff_us(now_us, s->t_us) > (int32_t)timeout_us) {
        fr->stale = true;
    }
    if (st == OB_ST_NO_DATA || fr->stale) {
        return stale_bit;
    }
    if (st != OB_ST_OK) {
        if (st == OB_ST_OUT_OF_RANGE) {
            return OB_F_RANGE;
        }
        if (st == OB_ST_E2E_ERROR) {
            return OB_F_E2E;
        }
        return OB_F_DEVICE;
    }
    return 0;
}

static void fresh_init(ob_fresh_t *f)
{
    f->count = 0;
    f->t_us = 0;
    f->stale = false;
    f->primed = false;
}

static void stuck_init(ob_stuck_t *m)
{
    m->primed = false;
    m->last_count = 0;
    m->last_value = 0.0f;
    m->since_us = 0;
}

void ob_supervisor_init(ob_supervisor_t *s, const ob_params_t *p)
{
    s->mode = OB_MODE_INIT;
    s->faults = 0;
    s->latched = 0;
    s->crit = false;
    s->degr = false;
    s->both_tips_lost = false;
    s->params_ok = true;
    s->gain_ok = true;
    s->terrain = false;
    s->u_prev = 0.0f;
    s->press_bad = s->tipl_bad = s->tipr_bad = false;
    s->trip_us = 0;
    s->arm_reason = OB_WHY_NONE;
    s->overrun_flag = false;
    s->overrun_cycles = 0;
    s->press_lost = false;
    s->press_ok_on = false;
    s->press_ok_since = 0;
    s->exc_hold = 0;
    s->exceptions = 0;
    s->track_on = true;
    s->u_sent = 0.0f;
    s->x1d_prev = 0.0f;
    s->spool_meas = 0.0f;
    s->spool_fresh = false;
    s->op_lost = false;
    s->crit_act = false;
    s->timing_bad = false;
    s->waiting = false;
    s->cfg_bad = false;
    s->refuse = OB_REFUSE_NONE;
    s->green_on = false;
    s->green_since = 0;
    s->resets = 0;
    s->enter_active = false;
    s->machine_expect = 0;
    s->machine_bound = false;
    s->machine_seen = 0;
    s->now_us = 0;
    s->ts_result = OB_TS_NOT_RUN;
    s->ts_goal_active = false;
    s->ts_t0 = 0;
    s->ts_u = 0.0f;
    s->ts_phase = 0;
    ob_supervisor_configure(s, p);
}

void ob_supervisor_configure(ob_supervisor_t *s, const ob_params_t *p)
{
    s->to_stroke = (uint32_t)p->timeout_stroke_us;
    s->to_press = (uint32_t)p->timeout_pressure_us;
    s->to_imu = (uint32_t)p->timeout_imu_us;
    s->to_tip = (uint32_t)p->timeout_tip_us;
    s->to_valve = (uint32_t)p->timeout_valve_us;
    s->to_op = (uint32_t)p->timeout_operator_us;
    s->zeta_max = p->zeta_max_rad;
    s->beta_max = p->beta_max_rad;
    s->tip_min = p->tip_min_m;
    s->zd_max = p->zeta_dot_max_rad_s;
    s->press_settle = (uint32_t)p->press_settle_us;
    s->stroke_lo = -OB_STROKE_TOL_M;
    s->stroke_hi = p->stroke_max_m + OB_STROKE_TOL_M;
    s->pl_rate_tol = p->plaus_rate_tol_rad_s;
    s->pl_tips_tol = p->plaus_tips_tol_rad;
    s->pl_window = (uint32_t)p->plaus_window_us;
    s->stuck_window = (uint32_t)p->stuck_window_us;
    s->stuck_u = p->stuck_u_min_v;
    s->p_max = 2.0f * p->ps_pa;
    s->pl_rate_on = false;
    s->pl_tips_on = false;
    s->pl_rate_since = 0;
    s->pl_tips_since = 0;
    s->slope_slow = 0.0f;
    s->slope_primed = false;
    s->slope_a = -ob_expm1f(-0.5f * OB_H_S); /* 1 - exp(-0.5 h) */
    stuck_init(&s->st_stroke);
    stuck_init(&s->st_rate);
    stuck_init(&s->st_roll);
    stuck_init(&s->st_pa);
    stuck_init(&s->st_pb);
    fresh_init(&s->fr_stroke);
    fresh_init(&s->fr_roll);
    fresh_init(&s->fr_rate);
    fresh_init(&s->fr_spool);
    fresh_init(&s->fr_pa);
    fresh_init(&s->fr_pb);
    fresh_init(&s->fr_tipl);
    fresh_init(&s->fr_tipr);
    fresh_init(&s->fr_op);
    ratemon_init(&s->rm_send, 0.05f, p->send_fail_max);
    ratemon_init(&s->rm_err, 0.1f, p->error_frames_max);
    ratemon_init(&s->rm_crc, 0.1f, p->serial_crc_max);
    ratemon_init(&s->rm_e2e, 0.1f, p->e2e_errors_max);
    ratemon_init(&s->rm_over, 0.05f, p->overrun_max_cycles + 0.5f);
    s->overrun_max = (uint32_t)p->overrun_max_cycles;
    /* motion plausibility */
    s->spool_model = 0.0f;
    s->spool_a = -ob_expm1f(-OB_H_S / p->mon_spool_tau_s); /* 1 - exp(-h / tau) */
    s->spool_res = 0.0f;
    s->spool_res_a = -ob_expm1f(-OB_H_S / p->mon_spool_res_tau_s);
    s->dir_open = 0.0f;
    s->dir_a = -ob_expm1f(-OB_H_S / p->mon_dir_tau_s);
    s->dir_settle = (uint32_t)p->mon_dir_settle_us;
    s->active_us = 0;
    s->spool_tol = p->mon_spool_tol;
    s->dir_min = p->mon_dir_min;
    s->dir_tol = p->mon_dir_rate_tol_rad_s;
    s->fast_k = p->mon_fast_rad_s;
    s->fast_tol = p->mon_fast_tol_rad_s;
    s->mon_window = (uint32_t)p->mon_window_us;
    s->track_max = p->track_err_max_rad;
    s->track_window = (uint32_t)p->track_window_us;
    s->spool_on = s->dir_on = s->fast_on = s->track_tmr_on = false;
    s->spool_since = s->dir_since = s->fast_since = s->track_since = 0;
    s->peak_spool_err = 0.0f;
    s->peak_dir_us = 0;
    s->peak_track_err = 0.0f;
    s->sk_ref = s->sk_lo = s->sk_hi = 0.0f;
    s->sk_on = false;
    s->sk_since = 0;
    s->sk_move = p->mon_stuck_move * (1.0f + OB_STUCK_MOVE_MARGIN); /* supervisor.py: a quantized move of exactly it */
    s->sk_swing = p->mon_stuck_swing;
    s->sk_time = (uint32_t)p->mon_stuck_us;
    s->peak_stuck_swing = 0.0f;
    s->u_max = p->u_max_v;
    /* resets and the test stroke; a new parameter set: the next ARM runs the test stroke again */
    s->heal_us = (uint32_t)p->heal_us;
    s->reset_max = (uint32_t)p->reset_max;
    s->test_ok = false;
    s->ts_u_v = p->ts_u_v;
    s->ts_settle = (uint32_t)p->ts_settle_us;
    s->ts_pulse = (uint32_t)p->ts_pulse_us;
    s->ts_gap = (uint32_t)p->ts_gap_us;
    s->ts_gain_lo = p->ts_gain_lo;
    s->ts_gain_hi = p->ts_gain_hi;
    s->ts_resp = (uint32_t)p->ts_resp_us;
    s->ts_zeta_max = p->ts_zeta_max_rad;
    s->ts_still = p->ts_still_rad;
    s->half_span = p->half_span_m;
    /* joint rate per volt the calibration predicts (supervisor.py configure: eq. 14, 6-9, 2, 5) */
    s->zd_per_v = p->theta4 / p->theta5 * ob_sqrtf(0.5f * p->ps_pa) / (0.5f * (p->a1_m2 + p->a2_m2));
    s->g1_mid = 0.0f;
    s->ts_x3_tol = 0.01f * p->ps_pa * p->a1_m2 / p->i_p_kgm2;
    s->ts_z0 = s->ts_zs = s->ts_x30 = s->ts_x3_hi = s->ts_x3_lo = 0.0f;
    s->ts_zmax = s->ts_zmin = s->ts_cap = s->ts_exp = s->ts_dz = 0.0f;
    s->ts_resp_ok = false;
    s->ts_started = false;
    s->ts_spool_n = 0;
    s->ts_tp = 0;
    s->ts_ucmd = 0.0f;
    s->ts_sp_max = 0.0f;
    s->ts_zd0 = 0.0f;
    /* instability */
    s->osc_amp = p->osc_rate_rad_s;
    s->osc_growth = p->osc_growth;
    s->osc_half_max = (uint32_t)p->osc_half_max_us;
    s->osc_sign = 0;
    s->osc_since = 0;
    s->osc_peak = s->osc_prev = 0.0f;
    s->osc_rail = false;
    s->osc_n = 0;
    s->late_tick = (uint32_t)p->late_tick_us;
    s->late_max = p->late_share_max;
    s->late_a = -ob_expm1f(-1000.0f / p->late_window_us); /* 1 - exp(-tick / window) */
    s->late_share = 0.0f;
    s->late_flag = false;
    s->peak_late_share = 0.0f;
    /* cross-checks (issue 23 items 8, 9; docs/safety.md 4.9) */
    s->xt_tol = p->xchk_tip_tol_m;
    s->xt_a = OB_H_S / p->xchk_tip_tau_s;
    s->xt_f = OB_H_S / OB_XT_LPF_S;
    s->xt_on = s->xt_red = false;
    s->xt_cs = s->xt_ds = s->xt_ch = s->xt_dh = 0.0f;
    s->xt_csc = s->xt_dsc = 0.0f;
    s->xt_side = 0;
    s->peak_xt_lie = 0.0f;
    s->xi_tol = p->xchk_imu_tol_rad;
    s->xi_lam = ob_expf(-OB_H_S / p->xchk_imu_tau_s);
    s->xi_on = s->xi_ok = false;
    s->xi_roll = s->xi_y = 0.0f;
    s->peak_xi = 0.0f;
}

/* supervisor.py check_imu_cross: the EKF roll's change against the integrated gyro (the estimator's offset- and
 * bias-corrected channels), leaky (xchk_imu_tau_s); beyond xchk_imu_tol_rad: a frozen roll or gyro, a scale
 * error, a bias step or a roll drift faster than the bias tracker */
static bool check_imu_cross(ob_supervisor_t *s, const ob_estimator_t *est, bool ok)
{
    float th = est->vartheta;
    float y;
    float ay;
    if (!ok) {
        s->xi_on = false;
        s->xi_y = 0.0f;
        return false;
    }
    if (!s->xi_on) {
        s->xi_on = true;
        s->xi_roll = th;
        s->xi_y = 0.0f;
        return false;
    }
    y = s->xi_lam * (s->xi_y + OB_H_S * est->vartheta_dot - (th - s->xi_roll));
    s->xi_roll = th;
    s->xi_y = y;
    ay = ob_fabsf(y);
    if (ay > s->peak_xi) {
        s->peak_xi = ay;
    }
    return ay > s->xi_tol;
}

/* supervisor.py check_tips_cross: each tip's ground height relative to P (s sin beta -/+ the reading, eq. 1-3),
 * their common (c) and opposite (d) changes against a memory (xchk_tip_tau_s), low-passed (OB_XT_LPF_S); a lie
 * on one sensor moves both, d need confirm a third of it: 2 min(|c|, 3 |d|) beyond xchk_tip_tol_m */
static bool check_tips_cross(ob_supervisor_t *s, const ob_estimator_t *est)
{
    float sb;
    float c;
    float d;
    float ch;
    float dh;
    float ac;
    float ad;
    float lie;
    if (s->mode == OB_MODE_SAFE || (s->mode == OB_MODE_STANDBY && s->op_lost)) {
        /* the core raises the main lift: both tips move by our own command; a lie found stays red */
        s->xt_on = false;
        return s->xt_red;
    }
    if (s->tipl_bad || s->tipr_bad) {
        s->xt_on = false;
        s->xt_red = false;
        return false;
    }
    sb = s->half_span * ob_sinf(est->beta);
    c = -0.5f * (est->tip_l + est->tip_r);
    d = sb - 0.5f * (est->tip_r - est->tip_l);
    if (!s->xt_on) {
        s->xt_on = true;
        s->xt_cs = c;
        s->xt_ds = d;
        s->xt_ch = s->xt_dh = 0.0f;
        s->xt_csc = s->xt_dsc = 0.0f;
        return false;
    }
    /* the memories move by h / xchk_tip_tau_s (3e-5) of a mm-sized residual: below half an ulp of a ~0.6 m
     * height, so summed compensated (Kahan), as supervisor.py */
    s->xt_cs = kahan_add(s->xt_cs, s->xt_a * (c - s->xt_cs), &s->xt_csc);
    s->xt_ds = kahan_add(s->xt_ds, s->xt_a * (d - s->xt_ds), &s->xt_dsc);
    ch = s->xt_ch + s->xt_f * ((c - s->xt_cs) - s->xt_ch);
    dh = s->xt_dh + s->xt_f * ((d - s->xt_ds) - s->xt_dh);
    s->xt_ch = ch;
    s->xt_dh = dh;
    ac = ob_fabsf(ch);
    ad = ob_fabsf(dh) * OB_XT_CONFIRM_INV;
    lie = 2.0f * (ac < ad ? ac : ad);
    if (lie > s->peak_xt_lie) {
        s->peak_xt_lie = lie;
    }
    s->xt_red = lie > s->xt_tol;
    if (s->xt_red) {
        s->xt_side = ((ch >= 0.0f) == (dh >= 0.0f)) ? 1 : -1;
    }
    return s->xt_red;
}

/* supervisor.py note_lateness: the share of late ticks; above late_share_max: INSTABILITY */
void ob_supervisor_note_lateness(ob_supervisor_t *s, uint32_t late_us)
{
    if (late_us > s->late_tick) {
        s->late_flag = true;
    }
}

/* supervisor.py check_oscillation: a limit cycle at the rails or a growing oscillation of the joint rate */
bool ob_supervisor_check_oscillation(ob_supervisor_t *s, float zd, uint32_t now_us, bool active)
{
    float h;
    int16_t sg;
    float ae;
    float us;
    if (!active) {
        s->osc_sign = 0;
        s->osc_n = 0;
        return false;
    }
    h = 0.25f * s->osc_amp;
    sg = zd > h ? 1 : (zd < -h ? -1 : 0);
    ae = zd >= 0.0f ? zd : -zd;
    /* either rail: a delay's limit cycle hits it against the motion (supervisor.py check_oscillation) */
    us = sg != 0 ? (s->u_sent >= 0.0f ? s->u_sent : -s->u_sent) : 0.0f;
    if (sg != 0 && sg != s->osc_sign) {
        if (s->osc_sign != 0) {
            uint32_t d = now_us - s->osc_since;
            float pk = s->osc_peak;
            bool bad = d <= s->osc_half_max
                       && ((s->osc_rail && pk > 0.5f * s->osc_amp)
                           || (pk > s->osc_amp && s->osc_prev > 0.0f && pk > s->osc_growth * s->osc_prev));
            s->osc_n = bad ? s->osc_n + 1u : 0u;
            s->osc_prev = pk;
        }
        s->osc_sign = sg;
        s->osc_since = now_us;
        s->osc_peak = ae;
        s->osc_rail = us >= 0.9f * s->u_max;
    } else if (sg == s->osc_sign && sg != 0) {
        if (ae > s->osc_peak) {
            s->osc_peak = ae;
        }
        if (us >= 0.9f * s->u_max) {
            s->osc_rail = true;
        }
        if (now_us - s->osc_since > s->osc_half_max) {
            s->osc_n = 0;
        }
    }
    return s->osc_n >= 3u;
}

void ob_supervisor_note_overrun(ob_supervisor_t *s, uint32_t missed_cycles)
{
    s->overrun_cycles += missed_cycles; /* modular, like every counter the rate monitors read */
    if (missed_cycles >= s->overrun_max) {
        s->overrun_flag = true;
    }
}

void ob_supervisor_check_inputs(ob_supervisor_t *s, const ob_inputs_t *inp, uint32_t now_us)
{
    uint32_t f = 0;
    bool crit = false;
    bool degr = false;
    uint32_t c;
    uint32_t pa;
    uint32_t pbb;
    uint32_t b;
    bool pb;
    bool tl;
    bool tr;
    bool cmd;
    uint32_t w;
    bool imu_frozen;
    bool settling;
    float sv;
    const ob_link_t *lk = &inp->link;
    bool wait;
    bool imu_on;
    uint32_t vb = sample_bits(&s->fr_spool, &inp->valve_spool, now_us, s->to_valve, OB_F_VALVE_STATUS_STALE);
    s->now_us = now_us;
    s->spool_fresh = vb == 0;
    s->spool_meas = inp->valve_spool.value;
    c = sample_bits(&s->fr_stroke, &inp->stroke_m, now_us, s->to_stroke, OB_F_STROKE_STALE)
        | sample_bits(&s->fr_roll, &inp->imu_roll_rad, now_us, s->to_imu, OB_F_IMU_STALE)
        | sample_bits(&s->fr_rate, &inp->imu_rate_rad_s, now_us, s->to_imu, OB_F_IMU_STALE)
        | vb;
    /* a critical signal never received is what INIT waits for (WAIT); once seen, its loss is critical */
    wait = inp->stroke_m.status == OB_ST_NO_DATA || inp->imu_roll_rad.status == OB_ST_NO_DATA
           || inp->imu_rate_rad_s.status == OB_ST_NO_DATA || inp->valve_spool.status == OB_ST_NO_DATA;
    s->waiting = wait;
    if (c != 0) {
        f |= c;
        if (!wait) {
            crit = true;
        }
    }
    sv = inp->stroke_m.value;
    if (sv < s->stroke_lo || sv > s->stroke_hi) { /* beyond the cylinder (a good frame, wrong reading) */
        f |= OB_F_BOOM_LIMIT;
        crit = true;
    }
    pa = sample_bits(&s->fr_pa, &inp->p_a_pa, now_us, s->to_press, OB_F_PRESSURE_STALE);
    if (pa == 0 && inp->p_a_pa.value > s->p_max) {
        pa = OB_F_RANGE;
    }
    pbb = sample_bits(&s->fr_pb, &inp->p_b_pa, now_us, s->to_press, OB_F_PRESSURE_STALE);
    if (pbb == 0 && inp->p_b_pa.value > s->p_max) {
        pbb = OB_F_RANGE;
    }
    f |= pa | pbb;
    pb = (pa | pbb) != 0;
    b = sample_bits(&s->fr_tipl, &inp->tip_left_m, now_us, s->to_tip, OB_F_TIP_LEFT_STALE);
    tl = b != 0;
    f |= b;
    b = sample_bits(&s->fr_tipr, &inp->tip_right_m, now_us, s->to_tip, OB_F_TIP_RIGHT_STALE);
    tr = b != 0;
    f |= b;
    /* cab terminal: watched once seen; silent or refused -> OPERATOR (arm/reset refused), silent -> STANDBY */
    s->op_lost = false;
    if (inp->op_request.status != OB_ST_NO_DATA) {
        if (sample_bits(&s->fr_op, &inp->op_request, now_us, s->to_op, OB_F_OPERATOR) != 0) {
            f |= OB_F_OPERATOR;
            s->op_lost = s->fr_op.stale;
        }
    }
    cmd = ob_fabsf(s->u_prev) > s->stuck_u;
    w = s->stuck_window;
    imu_on = !wait; /* nothing to freeze before the first sample */
    imu_frozen = stuck_update(&s->st_rate, &inp->imu_rate_rad_s, now_us, imu_on) > w;
    imu_frozen = stuck_update(&s->st_roll, &inp->imu_roll_rad, now_us, imu_on) > w && imu_frozen;
    if (stuck_update(&s->st_stroke, &inp->stroke_m, now_us, cmd) > w || imu_frozen) {
        f |= OB_F_STUCK;
        crit = true;
    }
    s->xi_ok = (c & OB_F_IMU_STALE) == 0u && !wait; /* the IMU cross-check runs on fresh, good samples */
    if (stuck_update(&s->st_pa, &inp->p_a_pa, now_us, cmd) > w
        || stuck_update(&s->st_pb, &inp->p_b_pa, now_us, cmd) > w) {
        f |= OB_F_STUCK;
        pb = true;
    }
    s->machine_seen = lk->machine_id;
    if (lk->bus_off) {
        f |= OB_F_BUS_OFF;
        crit = true;
    }
    if (lk->valve_fault) {
        f |= OB_F_VALVE_FAULT;
        crit = true;
    }
    /* one commander (hal/hal.py, hal/valve.py): another node sends our identifiers, or the valve's
     * command echo / enable disagrees with what we sent beyond its bound */
    if (lk->foreign_sender) {
        f |= OB_F_FOREIGN_SENDER;
        crit = true;
    }
    if (lk->valve_echo_fault) {
        f |= OB_F_VALVE_ECHO;
        crit = true;
    }
    if (ratemon_update(&s->rm_send, lk->send_failures)) {
        f |= OB_F_SEND_FAIL;
        crit = true;
    }
    if (ratemon_update(&s->rm_err, lk->error_frames)) {
        f |= OB_F_BUS_ERRORS;
        crit = true;
    }
    if (ratemon_update(&s->rm_crc, lk->serial_crc_errors)) {
        f |= OB_F_SERIAL_ERRORS;
        crit = true;
    }
    if (ratemon_update(&s->rm_e2e, lk->e2e_errors)) {
        f |= OB_F_E2E;
        crit = true;
    }
    { /* sustained lateness: the share of late ticks, one step of its average per tick */
        float sh = s->late_share + s->late_a * ((s->late_flag ? 1.0f : 0.0f) - s->late_share);
        s->late_flag = false;
        s->late_share = sh;
        if (sh > s->peak_late_share) {
            s->peak_late_share = sh;
        }
        /* loop timing is critical while the valve is driven; in INIT/STANDBY it refuses ARM, latches nothing */
        s->timing_bad = false;
        if (sh > s->late_max) {
            f |= OB_F_INSTABILITY;
            s->timing_bad = true;
        }
    }
    if (ratemon_update(&s->rm_over, s->overrun_cycles) || s->overrun_flag) {
        s->overrun_flag = false;
        f |= OB_F_OVERRUN;
        s->timing_bad = true;
    }
    if (s->exc_hold > 0u) {
        s->exc_hold -= 1u;
        f |= OB_F_TICK_EXCEPTION;
        crit = true;
    }
    /* a configuration fault: ARM refused, watchdog not serviced, no latch */
    s->cfg_bad = !(s->params_ok && s->gain_ok);
    if (!s->params_ok) {
        f |= OB_F_PARAMS_INVALID;
    }
    if (!s->gain_ok) {
        f |= OB_F_GAIN_CHECK;
    }
    /* pressures back: stay on the pressure-free law for press_settle while the observers converge (not
     * at start-up, INIT: no observer ran on them, and the E2E state machine holds back the first frame) */
    if (pb) {
        s->press_lost = true;
    } else if (s->press_lost) {
        s->press_lost = false;
        s->press_ok_on = s->mode != OB_MODE_INIT;
        s->press_ok_since = now_us;
    }
    settling = false;
    if (!pb && s->press_ok_on) {
        if (now_us - s->press_ok_since < s->press_settle) { /* modular age */
            settling = true;
        } else {
            s->press_ok_on = false; /* settled: no age is kept that could wrap */
        }
    }
    if (pb || settling) {
        degr = true;
    }
    if (tl || tr) {
        degr = true;
    }
    s->press_bad = pb || settling;
    s->tipl_bad = tl;
    s->tipr_bad = tr;
    s->both_tips_lost = tl && tr;
    s->faults = f;
    s->crit = crit;
    s->degr = degr;
}

static void test_start(ob_supervisor_t *s, uint32_t now_us, bool goal_active)
{
    s->ts_result = OB_TS_RUNNING;
    s->ts_goal_active = goal_active;
    s->ts_t0 = now_us;
    s->ts_phase = 0;
    s->ts_u = 0.0f;
    s->ts_spool_n = 0;
    s->ts_started = false;
}

/* supervisor.py _test_verdict_on_abort */
static void test_verdict_on_abort(ob_supervisor_t *s)
{
    if (s->ts_result != OB_TS_RUNNING) {
        return;
    }
    if ((s->faults & OB_F_SPOOL) != 0u) {
        s->ts_result = (s->spool_meas > 0.5f || s->spool_meas < -0.5f) ? OB_TS_HARD_OVER : OB_TS_NO_RESPONSE;
    } else if ((s->faults & OB_F_MOTION) != 0u) {
        s->ts_result = OB_TS_HARD_OVER;
    } else {
        s->ts_result = OB_TS_ABORTED;
    }
}

bool ob_supervisor_apply(ob_supervisor_t *s, uint16_t e, uint32_t now_us)
{
    uint16_t m = s->mode;
    uint16_t a = MODE_ACTION[m][e];
    if (a == OB_ACT_REFUSE) {
        s->refuse = OB_REFUSE_NOT_IN_THIS_MODE;
        return false;
    }
    if (a == OB_ACT_LATCH) {
        if (m == OB_MODE_TEST) {
            test_verdict_on_abort(s);
            s->faults |= OB_F_TEST_STROKE;
        }
        s->latched |= s->faults;
        s->trip_us = now_us;
    } else if (a == OB_ACT_START_TEST) {
        test_start(s, now_us, e == OB_EV_ARM);
    } else if (a == OB_ACT_ENTER_ACTIVE) {
        s->enter_active = true;
    } else if (a == OB_ACT_ARM_AFTER) {
        s->ts_goal_active = true;
    } else if (a == OB_ACT_PASS || a == OB_ACT_PASS_ACTIVE) {
        s->latched = 0;
        s->test_ok = true;
        s->ts_result = OB_TS_PASSED;
        if (a == OB_ACT_PASS_ACTIVE) {
            s->enter_active = true;
        }
    }
    s->mode = MODE_NEXT[m][e];
    return true;
}

static void supervisor_decide(ob_supervisor_t *s, uint32_t now_us, int16_t test_ev)
{
    uint16_t e;
    if (s->crit) {
        e = OB_EV_CRIT;
    } else if (s->crit_act) {
        e = OB_EV_CRIT_ACT;
    } else if (s->waiting) {
        e = OB_EV_WAIT;
    } else if (test_ev >= 0) {
        e = (uint16_t)test_ev;
    } else if (s->op_lost) {
        e = OB_EV_OP_LOST;
    } else if (s->degr) {
        e = OB_EV_DEGR;
    } else {
        e = OB_EV_GREEN;
    }
    (void)ob_supervisor_apply(s, e, now_us);
}

bool ob_supervisor_watchdog_ok(const ob_supervisor_t *s)
{
    uint16_t m = s->mode;
    return (m == OB_MODE_STANDBY || m == OB_MODE_ACTIVE || m == OB_MODE_DEGRADED || m == OB_MODE_TEST) && !s->crit
           && !s->cfg_bad && !s->timing_bad;
}

static void pulse_start(ob_supervisor_t *s, float z, float x3, float zd, int16_t phase, uint32_t now_us)
{
    s->ts_phase = phase;
    s->ts_tp = now_us;
    /* a boom still coasting from the last pulse: judged against the straight continuation of that motion */
    s->ts_zd0 = (zd > -OB_TS_ZD0_MAX && zd < OB_TS_ZD0_MAX) ? zd : (zd > 0.0f ? OB_TS_ZD0_MAX : -OB_TS_ZD0_MAX);
    s->ts_z0 = z;
    s->ts_x30 = x3;
    s->ts_x3_hi = s->ts_x3_lo = 0.0f;
    s->ts_zmax = s->ts_zmin = 0.0f;
    s->ts_sp_max = 0.0f;
    s->ts_resp_ok = false;
}

static void pulse_track(ob_supervisor_t *s, float z, float x3, float d, uint32_t t_in)
{
    float v = d * (z - s->ts_z0 - s->ts_zd0 * ((float)t_in * 1e-6f));
    if (v > s->ts_zmax) {
        s->ts_zmax = v;
    }
    if (v < s->ts_zmin) {
        s->ts_zmin = v;
    }
    s->ts_dz = v;
    if (t_in <= OB_TS_X3_WINDOW_US) {
        float x = d * (x3 - s->ts_x30);
        if (x > s->ts_x3_hi) {
            s->ts_x3_hi = x;
        }
        if (x < s->ts_x3_lo) {
            s->ts_x3_lo = x;
        }
    }
    if (s->spool_fresh) {
        float sp = d * s->spool_meas;
        if (sp > s->ts_sp_max) {
            s->ts_sp_max = sp;
        }
    }
    if (!s->ts_resp_ok && t_in <= s->ts_resp && v >= s->ts_gain_lo * s->ts_exp) {
        s->ts_resp_ok = true;
    }
}

static int16_t pulse_judge(const ob_supervisor_t *s)
{
    float e = s->ts_exp;
    float lo = s->ts_gain_lo * e;
    if (s->ts_sp_max < 0.5f * s->ts_ucmd / s->u_max) { /* the spool echo did not follow */
        return OB_TS_NO_RESPONSE;
    }
    if (s->ts_zmin < -lo && -s->ts_zmin > s->ts_zmax) {
        if (!s->press_bad && s->ts_x3_hi > s->ts_x3_tol && s->ts_x3_hi > -s->ts_x3_lo) {
            return OB_TS_INVERTED_STROKE;
        }
        return OB_TS_INVERTED_GAIN;
    }
    if (s->ts_zmax < lo) {
        return OB_TS_NO_RESPONSE;
    }
    if (s->ts_zmax > s->ts_gain_hi * e) {
        return OB_TS_HARD_OVER;
    }
    if (!s->ts_resp_ok) {
        return OB_TS_SLOW;
    }
    return OB_TS_NOT_RUN;
}

/* supervisor.py test_stroke: one TEST tick; the event (OB_EV_TEST_FAIL / _PASS / _PASS_ARM) or -1 */
static int16_t test_stroke(ob_supervisor_t *s, const ob_estimator_t *est, uint32_t now_us)
{
    float z = est->zeta;
    float x3 = est->x3;
    uint32_t t;
    uint32_t st = s->ts_settle;
    uint32_t pu = s->ts_pulse;
    uint32_t gp = s->ts_gap;
    float dz;
    float adz;
    int16_t fail = OB_TS_NOT_RUN;
    int16_t ph;
    if (!s->ts_started) {
        float cap = s->ts_zeta_max;
        float g1 = s->g1_mid > 1e-3f ? s->g1_mid : 1e-3f;
        float ex;
        float uc = s->ts_u_v;
        s->ts_started = true;
        s->ts_zs = z;
        if (!(s->tipl_bad || s->tipr_bad) && s->tip_min > 0.0f) {
            /* the clearance, as the tip limit sees it (crop mode: the farthest echo, ob_estimation.c) */
            float lo = est->clear_l < est->clear_r ? est->clear_l : est->clear_r;
            float c2 = 0.5f * (lo - s->tip_min) / s->half_span;
            if (c2 < cap) {
                cap = c2;
            }
        }
        if (cap < 0.0f) {
            cap = 0.0f;
        }
        s->ts_cap = cap;
        ex = s->zd_per_v * s->ts_u_v / g1 * ((float)s->ts_pulse * 1e-6f);
        if (ex > 0.4f * cap) {
            uc = uc * (0.4f * cap / ex);
            ex = 0.4f * cap;
        }
        s->ts_ucmd = uc;
        s->ts_exp = ex;
    }
    t = now_us - s->ts_t0;
    dz = z - s->ts_zs;
    adz = dz >= 0.0f ? dz : -dz;
    if (adz > s->ts_cap) {
        fail = OB_TS_HARD_OVER;
    }
    ph = s->ts_phase;
    if (ph == 0) {
        float sp = s->spool_meas;
        s->ts_u = 0.0f;
        if (s->spool_fresh && (sp > 0.3f || sp < -0.3f)) {
            s->ts_spool_n += 1u;
            if (s->ts_spool_n >= 5u) {
                fail = OB_TS_HARD_OVER;
            }
        } else {
            s->ts_spool_n = 0;
        }
        if (adz > s->ts_still) {
            fail = OB_TS_HARD_OVER;
        }
        if (t >= st) {
            pulse_start(s, z, x3, est->zeta_dot, 1, now_us);
        }
    } else if (ph == 1 || ph == 3) {
        float d = ph == 1 ? 1.0f : -1.0f;
        uint32_t t_in = now_us - s->ts_tp;
        s->ts_u = d * s->ts_ucmd;
        pulse_track(s, z, x3, d, t_in);
        if (t_in >= pu) {
            s->ts_phase = (int16_t)(ph + 1);
            s->ts_u = 0.0f;
        }
    } else { /* a gap until the joint is still, then the pulse before it is judged */
        float d = ph == 2 ? 1.0f : -1.0f;
        uint32_t t_in = now_us - s->ts_tp;
        float zd = est->zeta_dot;
        bool still = zd > -OB_TS_STILL_RAD_S && zd < OB_TS_STILL_RAD_S;
        s->ts_u = 0.0f;
        pulse_track(s, z, x3, d, t_in);
        if (t_in >= pu + gp && (still || t_in >= pu + 3u * gp)) {
            fail = pulse_judge(s);
            if (fail == OB_TS_NOT_RUN) {
                if (ph == 2) {
                    pulse_start(s, z, x3, est->zeta_dot, 3, now_us);
                } else {
                    return s->ts_goal_active ? (int16_t)OB_EV_TEST_PASS_ARM : (int16_t)OB_EV_TEST_PASS;
                }
            }
        }
    }
    if (fail != OB_TS_NOT_RUN) {
        s->ts_result = fail;
        s->ts_u = 0.0f;
        return (int16_t)OB_EV_TEST_FAIL;
    }
    return -1;
}

void ob_supervisor_check_estimates(ob_supervisor_t *s, const ob_estimator_t *est, uint32_t now_us)
{
    uint32_t f = s->faults;
    bool crit = s->crit;
    bool cact = false;
    int16_t ev = -1;
    float b = est->beta;
    float x3 = est->x3;
    float zd = est->zeta_dot;
    if (!(ob_isfinite(b) && ob_isfinite(est->beta_dot) && ob_isfinite(x3) && ob_isfinite(zd))) {
        f |= OB_F_NON_FINITE;
        crit = true;
    } else {
        float tm = s->tip_min;
        if (ob_fabsf(est->zeta) > s->zeta_max || ob_fabsf(b) > s->beta_max) {
            f |= OB_F_BOOM_LIMIT;
            crit = true;
        }
        /* the clearance: the reading, or in crop mode the farthest echo (ob_echo_push) */
        if (tm > 0.0f && ((!s->tipl_bad && est->clear_l < tm) || (!s->tipr_bad && est->clear_r < tm))) {
            f |= OB_F_BOOM_LIMIT;
            cact = true;
        }
        if (ob_fabsf(zd) > s->zd_max) {
            f |= OB_F_PLAUSIBILITY_RATE;
            crit = true;
        }
        if (ob_fabsf(est->roll_rate_diff) > s->pl_rate_tol) {
            if (timer_age(&s->pl_rate_on, &s->pl_rate_since, now_us) >= s->pl_window) {
                f |= OB_F_PLAUSIBILITY_RATE;
                crit = true;
            }
        } else {
            s->pl_rate_on = false;
        }
        if (!(s->tipl_bad || s->tipr_bad)) {
            float gs = est->ground_slope;
            if (!s->slope_primed) {
                s->slope_slow = gs;
                s->slope_primed = true;
            }
            s->slope_slow += s->slope_a * (gs - s->slope_slow);
            if (ob_fabsf(gs - s->slope_slow) > s->pl_tips_tol) {
                if (timer_age(&s->pl_tips_on, &s->pl_tips_since, now_us) >= s->pl_window) {
                    f |= OB_F_PLAUSIBILITY_TIPS;
                    s->degr = true;
                }
            } else {
                s->pl_tips_on = false;
            }
        } else {
            s->pl_tips_on = false;
        }
        if (check_imu_cross(s, est, s->xi_ok)) {
            f |= OB_F_CROSSCHECK;
            crit = true;
        }
        /* one ultrasonic against the other, IMU roll, stroke and the linkage: critical while the tips steer */
        if (check_tips_cross(s, est)) {
            f |= OB_F_CROSSCHECK;
            if (s->terrain) {
                cact = true;
            } else {
                s->degr = true;
            }
        }
    }
    if (s->both_tips_lost && s->terrain) {
        cact = true;
    }
    if (s->timing_bad) {
        cact = true;
    }
    {
        uint32_t m = ob_supervisor_check_motion(s, est->zeta_dot, est->beta - s->x1d_prev, now_us);
        if (m != 0u) {
            f |= m;
            crit = true;
        }
        if (ob_supervisor_check_oscillation(s, est->zeta_dot, now_us,
                                            s->mode == OB_MODE_ACTIVE || s->mode == OB_MODE_DEGRADED)) {
            f |= OB_F_INSTABILITY;
            crit = true;
        }
    }
    s->faults = f;
    s->crit = crit;
    s->crit_act = cact;
    if (f != 0u) { /* the healing timer of a RESET: every monitor green since */
        s->green_on = false;
    } else if (!s->green_on) {
        s->green_on = true;
        s->green_since = now_us;
    } else {
        (void)age_us(now_us, &s->green_since); /* held, so the modular age never wraps */
    }
    if (s->mode == OB_MODE_TEST) {
        ev = test_stroke(s, est, now_us);
    }
    supervisor_decide(s, now_us, ev);
}

/* check_motion: motion plausibility (issue 12 item 2), the fault bits SPOOL, MOTION, TRACKING; see
 * supervisor.py for the monitors. Persistence timers: modular ages held at OB_AGE_CAP_US. */
uint32_t ob_supervisor_check_motion(ob_supervisor_t *s, float zd, float err, uint32_t now_us)
{
    uint32_t f = 0;
    float uf = s->u_sent / s->u_max;
    float m = s->spool_model + s->spool_a * (uf - s->spool_model);
    float o;
    float dm;
    float dt;
    float azd;
    float am;
    uint32_t w = s->mon_window;
    bool active = s->mode == OB_MODE_ACTIVE || s->mode == OB_MODE_DEGRADED;
    s->spool_model = m;
    o = s->dir_open + s->dir_a * (uf - s->dir_open);
    s->dir_open = o;
    if (active) {
        if (s->active_us <= s->dir_settle) { /* bounded: counts only up to the settle time */
            s->active_us += 1000u;
        }
    } else {
        s->active_us = 0;
    }
    /* reported spool vs the model */
    if (s->spool_fresh) {
        float r = s->spool_res + s->spool_res_a * (s->spool_meas - m - s->spool_res);
        s->spool_res = r;
        if (r < 0.0f) {
            r = -r;
        }
        if (r > s->peak_spool_err) {
            s->peak_spool_err = r;
        }
        if (r > s->spool_tol) {
            if (timer_age(&s->spool_on, &s->spool_since, now_us) >= w) {
                f |= OB_F_SPOOL;
            }
        } else {
            s->spool_on = false;
        }
    } else {
        s->spool_on = false;
    }
    /* the reported spool stays put while the model moves (a spool frozen near null) */
    if (s->spool_fresh) {
        float sp = s->spool_meas;
        float ds = sp - s->sk_ref;
        if (!s->sk_on || ds > s->sk_move || ds < -s->sk_move) {
            s->sk_ref = sp;
            s->sk_lo = m;
            s->sk_hi = m;
            s->sk_since = now_us;
            s->sk_on = true;
        } else {
            if (m < s->sk_lo) {
                s->sk_lo = m;
            }
            if (m > s->sk_hi) {
                s->sk_hi = m;
            }
            if (age_us(now_us, &s->sk_since) >= s->sk_time) {
                /* both ways: a lagging model converging on a fast (or saturated) spool is one-sided */
                float sw = s->sk_hi - s->sk_ref;
                if (s->sk_ref - s->sk_lo < sw) {
                    sw = s->sk_ref - s->sk_lo;
                }
                if (sw > s->peak_stuck_swing) {
                    s->peak_stuck_swing = sw;
                }
                if (sw > s->sk_swing) {
                    f |= OB_F_SPOOL;
                }
            }
        }
    } else {
        s->sk_on = false;
    }
    /* joint rate against the sustained opening */
    dm = s->dir_min;
    dt = s->dir_tol;
    if (active && s->active_us > s->dir_settle && ((o > dm && zd < -dt) || (o < -dm && zd > dt))) {
        uint32_t d;
        d = timer_age(&s->dir_on, &s->dir_since, now_us);
        if (d > s->peak_dir_us) {
            s->peak_dir_us = d;
        }
        if (d >= w) {
            f |= OB_F_MOTION;
        }
    } else {
        s->dir_on = false;
    }
    /* faster than the opening allows */
    azd = zd >= 0.0f ? zd : -zd;
    am = m >= 0.0f ? m : -m;
    if (azd > s->fast_k * am + s->fast_tol) {
        if (timer_age(&s->fast_on, &s->fast_since, now_us) >= w) {
            f |= OB_F_MOTION;
        }
    } else {
        s->fast_on = false;
    }
    /* tracking-error bound */
    if (active && s->track_on) {
        float ae = err >= 0.0f ? err : -err;
        if (ae > s->peak_track_err) {
            s->peak_track_err = ae;
        }
        if (ae > s->track_max) {
            if (timer_age(&s->track_tmr_on, &s->track_since, now_us) >= s->track_window) {
                f |= OB_F_TRACKING;
            }
        } else {
            s->track_tmr_on = false;
        }
    } else {
        s->track_tmr_on = false;
    }
    return f;
}

void ob_supervisor_note_nonfinite(ob_supervisor_t *s, uint32_t now_us)
{
    s->faults |= OB_F_NON_FINITE;
    s->crit = true;
    if (s->mode != OB_MODE_SAFE) {
        (void)ob_supervisor_apply(s, OB_EV_CRIT, now_us);
    }
}

/* an exception escaped the tick (the app's handler): latch SAFE at once (any mode) */
void ob_supervisor_note_exception(ob_supervisor_t *s, uint32_t now_us)
{
    s->exceptions += 1u; /* modular */
    s->exc_hold = OB_EXC_HOLD_TICKS;
    s->faults |= OB_F_TICK_EXCEPTION;
    s->crit = true;
    if (s->mode != OB_MODE_SAFE) {
        (void)ob_supervisor_apply(s, OB_EV_CRIT, now_us);
    }
}

/* supervisor.py arm: STANDBY -> TEST (test stroke due) or ACTIVE; in TEST the stroke then ends in ACTIVE */
bool ob_supervisor_arm(ob_supervisor_t *s)
{
    if (s->mode == OB_MODE_STANDBY) {
        int16_t why = OB_REFUSE_NONE;
        if (s->cfg_bad) {
            why = OB_REFUSE_CALIBRATION;
        } else if (s->faults != 0u) {
            why = OB_REFUSE_FAULT_PRESENT;
        } else if (s->crit_act) {
            why = OB_REFUSE_MONITORS_NOT_GREEN;
        } else if (s->machine_bound && s->machine_seen != s->machine_expect) {
            why = OB_REFUSE_MACHINE_MISMATCH;
        }
        if (why != OB_REFUSE_NONE) {
            s->refuse = why;
            s->arm_reason = why == OB_REFUSE_FAULT_PRESENT ? OB_WHY_FAULTS : OB_WHY_REFUSE;
            return false;
        }
    }
    if (!ob_supervisor_apply(s, s->test_ok ? OB_EV_ARM_TESTED : OB_EV_ARM, s->now_us)) {
        s->arm_reason = OB_WHY_MODE;
        return false;
    }
    s->refuse = OB_REFUSE_NONE;
    s->arm_reason = OB_WHY_NONE;
    return true;
}

/* supervisor.py reset: SAFE -> TEST when every monitor was green for heal_us and resets < reset_max */
bool ob_supervisor_reset(ob_supervisor_t *s)
{
    int16_t why = OB_REFUSE_NONE;
    if (s->mode != OB_MODE_SAFE) {
        bool ok = ob_supervisor_apply(s, OB_EV_RESET, s->now_us);
        if (!ok) {
            s->arm_reason = OB_WHY_REFUSE;
        }
        return ok;
    }
    if (s->faults != 0u) {
        why = OB_REFUSE_FAULT_PRESENT;
    } else if (!s->green_on || s->now_us - s->green_since < s->heal_us) {
        why = OB_REFUSE_HEALING;
    } else if (s->resets >= s->reset_max) {
        why = OB_REFUSE_RESET_LIMIT;
    } else if (s->machine_bound && s->machine_seen != s->machine_expect) {
        why = OB_REFUSE_MACHINE_MISMATCH;
    }
    if (why != OB_REFUSE_NONE) {
        s->refuse = why;
        s->arm_reason = why == OB_REFUSE_FAULT_PRESENT ? OB_WHY_RESET_FAULTS : OB_WHY_REFUSE;
        return false;
    }
    s->resets += 1u;
    s->refuse = OB_REFUSE_NONE;
    s->arm_reason = OB_WHY_NONE;
    return ob_supervisor_apply(s, OB_EV_RESET, s->now_us);
}

void ob_supervisor_disarm(ob_supervisor_t *s)
{
    (void)ob_supervisor_apply(s, OB_EV_DISARM, s->now_us);
}
