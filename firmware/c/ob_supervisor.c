/* supervisor.py: input checks, estimate checks, the mode (design.md "Safety concept", can_and_safety 4.5). */
#include "ob_core.h"

static uint32_t age_us(uint32_t now_us, uint32_t *since_us) /* modular age, held at OB_AGE_CAP_US */
{
    uint32_t age = now_us - *since_us;
    if (age > OB_AGE_CAP_US) {
        *since_us = now_us - OB_AGE_CAP_US;
        age = OB_AGE_CAP_US;
    }
    return age;
}

/* StuckMonitor.update: the time (us) the value has been frozen while commanded */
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
    ob_supervisor_configure(s, p);
}

void ob_supervisor_configure(ob_supervisor_t *s, const ob_params_t *p)
{
    s->to_stroke = (uint32_t)p->timeout_stroke_us;
    s->to_press = (uint32_t)p->timeout_pressure_us;
    s->to_imu = (uint32_t)p->timeout_imu_us;
    s->to_tip = (uint32_t)p->timeout_tip_us;
    s->to_valve = (uint32_t)p->timeout_valve_us;
    s->zeta_max = p->zeta_max_rad;
    s->beta_max = p->beta_max_rad;
    s->tip_min = p->tip_min_m;
    s->zd_max = p->zeta_dot_max_rad_s;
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
    ratemon_init(&s->rm_send, 0.05f, p->send_fail_max);
    ratemon_init(&s->rm_err, 0.1f, p->error_frames_max);
    ratemon_init(&s->rm_crc, 0.1f, p->serial_crc_max);
    ratemon_init(&s->rm_e2e, 0.1f, p->e2e_errors_max);
    ratemon_init(&s->rm_over, 0.05f, p->overrun_max_cycles + 0.5f);
    s->overrun_max = (uint32_t)p->overrun_max_cycles;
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
    const ob_link_t *lk = &inp->link;
    c = sample_bits(&s->fr_stroke, &inp->stroke_m, now_us, s->to_stroke, OB_F_STROKE_STALE)
        | sample_bits(&s->fr_roll, &inp->imu_roll_rad, now_us, s->to_imu, OB_F_IMU_STALE)
        | sample_bits(&s->fr_rate, &inp->imu_rate_rad_s, now_us, s->to_imu, OB_F_IMU_STALE)
        | sample_bits(&s->fr_spool, &inp->valve_spool, now_us, s->to_valve, OB_F_VALVE_STATUS_STALE);
    if (c != 0) {
        f |= c;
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
    cmd = ob_fabsf(s->u_prev) > s->stuck_u;
    w = s->stuck_window;
    imu_frozen = stuck_update(&s->st_rate, &inp->imu_rate_rad_s, now_us, true) > w;
    imu_frozen = stuck_update(&s->st_roll, &inp->imu_roll_rad, now_us, true) > w && imu_frozen;
    if (stuck_update(&s->st_stroke, &inp->stroke_m, now_us, cmd) > w || imu_frozen) {
        f |= OB_F_STUCK;
        crit = true;
    }
    if (stuck_update(&s->st_pa, &inp->p_a_pa, now_us, cmd) > w
        || stuck_update(&s->st_pb, &inp->p_b_pa, now_us, cmd) > w) {
        f |= OB_F_STUCK;
        pb = true;
    }
    if (lk->bus_off) {
        f |= OB_F_BUS_OFF;
        crit = true;
    }
    if (lk->valve_fault) {
        f |= OB_F_VALVE_FAULT;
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
    if (ratemon_update(&s->rm_over, s->overrun_cycles) || s->overrun_flag) {
        s->overrun_flag = false;
        f |= OB_F_OVERRUN;
        crit = true;
    }
    if (!s->params_ok) {
        f |= OB_F_PARAMS_INVALID;
        crit = true;
    }
    if (!s->gain_ok) {
        f |= OB_F_GAIN_CHECK;
        crit = true;
    }
    if (pb) {
        degr = true;
    }
    if (tl || tr) {
        degr = true;
    }
    s->press_bad = pb;
    s->tipl_bad = tl;
    s->tipr_bad = tr;
    s->both_tips_lost = tl && tr;
    s->faults = f;
    s->crit = crit;
    s->degr = degr;
}

static void supervisor_decide(ob_supervisor_t *s, uint32_t now_us)
{
    uint16_t m = s->mode;
    if (m == OB_MODE_SAFE) {
        return;
    }
    if (m == OB_MODE_INIT) {
        if (!s->crit) {
            s->mode = OB_MODE_STANDBY;
        }
        return;
    }
    if (m == OB_MODE_STANDBY) {
        return;
    }
    if (s->crit) {
        s->mode = OB_MODE_SAFE;
        s->latched = s->faults;
        s->trip_us = now_us;
    } else if (s->degr) {
        s->mode = OB_MODE_DEGRADED;
    } else {
        s->mode = OB_MODE_ACTIVE;
    }
}

void ob_supervisor_check_estimates(ob_supervisor_t *s, const ob_estimator_t *est, uint32_t now_us)
{
    uint32_t f = s->faults;
    bool crit = s->crit;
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
        if (tm > 0.0f && ((!s->tipl_bad && est->tip_l < tm) || (!s->tipr_bad && est->tip_r < tm))) {
            f |= OB_F_BOOM_LIMIT;
            crit = true;
        }
        if (ob_fabsf(zd) > s->zd_max) {
            f |= OB_F_PLAUSIBILITY_RATE;
            crit = true;
        }
        if (ob_fabsf(est->roll_rate_diff) > s->pl_rate_tol) {
            if (!s->pl_rate_on) {
                s->pl_rate_on = true;
                s->pl_rate_since = now_us;
            }
            if (age_us(now_us, &s->pl_rate_since) >= s->pl_window) {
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
                if (!s->pl_tips_on) {
                    s->pl_tips_on = true;
                    s->pl_tips_since = now_us;
                }
                if (age_us(now_us, &s->pl_tips_since) >= s->pl_window) {
                    f |= OB_F_PLAUSIBILITY_TIPS;
                    s->degr = true;
                }
            } else {
                s->pl_tips_on = false;
            }
        } else {
            s->pl_tips_on = false;
        }
    }
    if (s->both_tips_lost && s->terrain) {
        crit = true;
    }
    s->faults = f;
    s->crit = crit;
    supervisor_decide(s, now_us);
}

void ob_supervisor_note_nonfinite(ob_supervisor_t *s, uint32_t now_us)
{
    s->faults |= OB_F_NON_FINITE;
    s->crit = true;
    if (s->mode == OB_MODE_ACTIVE || s->mode == OB_MODE_DEGRADED) {
        s->mode = OB_MODE_SAFE;
        s->latched = s->faults;
        s->trip_us = now_us;
    }
}

bool ob_supervisor_arm(ob_supervisor_t *s)
{
    if (s->mode != OB_MODE_STANDBY) {
        s->arm_reason = OB_WHY_MODE;
        return false;
    }
    if (s->faults != 0) {
        s->arm_reason = OB_WHY_FAULTS;
        return false;
    }
    s->mode = OB_MODE_ACTIVE;
    s->arm_reason = OB_WHY_NONE;
    return true;
}

bool ob_supervisor_reset(ob_supervisor_t *s)
{
    if (s->mode != OB_MODE_SAFE) {
        return s->mode == OB_MODE_STANDBY;
    }
    if (s->faults != 0) {
        s->arm_reason = OB_WHY_RESET_FAULTS;
        return false;
    }
    s->mode = OB_MODE_STANDBY;
    s->latched = 0;
    return true;
}

void ob_supervisor_disarm(ob_supervisor_t *s)
{
    if (s->mode == OB_MODE_ACTIVE || s->mode == OB_MODE_DEGRADED) {
        s->mode = OB_MODE_STANDBY;
    }
}
