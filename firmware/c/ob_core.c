/* core.py: the tick in design.md's fixed order, configuration, operator requests.
 *
 * 1 supervisor check_inputs  2 estimation  3 supervisor check_estimates  4 reference  5 observers correct
 * 6 law  7 saturation + rate limit + mode override  8 observers store  9 command shaping + telemetry.
 */
#include <stddef.h>

#include "ob_core.h"

#define OB_LIFT_RAISE_US 4000000u /* core.py LIFT_RAISE_US */

/* m2 of eq. 16 while no law runs (keeps the D1 observer consistent in STANDBY) */
static float m2_idle(const ob_core_t *c)
{
    return ob_m2_model(&c->est, c->p.theta1, c->p.theta2, c->p.theta3, 0.0f);
}

static bool is_active(uint16_t m)
{
    return m == OB_MODE_ACTIVE || m == OB_MODE_DEGRADED;
}

void ob_core_init(ob_core_t *c, int16_t law)
{
    ob_params_t p;
    ob_sample_t *s = &c->inputs.stroke_m;
    int16_t i;
    c->law_name = law;
    /* Inputs() defaults: stroke 0.09 m, tips 0.5 m, others 0, no data (every sample before the link) */
    for (i = 0; i < (int16_t)(offsetof(ob_inputs_t, link) / sizeof(ob_sample_t)); i++) {
        s[i].value = 0.0f;
        s[i].t_us = 0;
        s[i].status = OB_ST_NO_DATA;
        s[i].count = 0;
        s[i].rejects = 0;
    }
    c->inputs.stroke_m.value = 0.09f;
    c->inputs.tip_left_m.value = 0.5f;
    c->inputs.tip_right_m.value = 0.5f;
    c->inputs.link.bus_off = false;
    c->inputs.link.error_frames = 0;
    c->inputs.link.send_failures = 0;
    c->inputs.link.e2e_errors = 0;
    c->inputs.link.wrong_dlc = 0;
    c->inputs.link.unknown_ids = 0;
    c->inputs.link.serial_crc_errors = 0;
    c->inputs.link.serial_bytes_dropped = 0;
    c->inputs.link.valve_fault = false;
    c->inputs.link.valve_enabled = false;
    c->inputs.link.machine_id = 0;
    c->inputs.link.foreign_frames = 0;
    c->inputs.link.foreign_sender = false;
    c->inputs.link.valve_echo_errors = 0;
    c->inputs.link.valve_echo_fault = false;
    c->command.u_v = 0.0f;
    c->command.enable = false;
    c->command.t_us = 0;
    c->command.lift = OB_LIFT_NONE;
    c->lift_on = false;
    c->lift_t0_us = 0;
    c->telemetry.t_us = 0;
    c->telemetry.mode = OB_MODE_INIT;
    c->telemetry.faults = 0;
    c->telemetry.beta_rad = c->telemetry.vartheta_rad = c->telemetry.zeta_rad = 0.0f;
    c->telemetry.zeta_dot_rad_s = c->telemetry.x1d_rad = c->telemetry.x3_n_kgm2 = 0.0f;
    c->telemetry.d1_hat_rad_s2 = c->telemetry.d2_hat_n_kgm2_s = c->telemetry.u_law_v = 0.0f;
    c->telemetry.saturated = false;
    c->telemetry.ground_angle_rad = 0.0f;
    c->telemetry.tick_count = 0;
    c->telemetry.op_refused = false;
    c->telemetry.refuse_reason = OB_REFUSE_NONE;
    c->telemetry.test_stroke = OB_TS_NOT_RUN;
    c->telemetry.op_nonce = 0;
    c->telemetry.nonce_refusals = 0;
    c->u_prev = 0.0f;
    c->tick_count = 0;
    c->last_now_us = 0;
    c->obs_held = false;
    c->op_count = 0;
    c->op_prev = -1;
    c->op_refused = false;
    c->op_refuse = OB_REFUSE_NONE;
    ob_nonce_seed(&c->nonce, 0u);
    ob_params_defaults(&p);
    c->p = p;
    ob_estimator_init(&c->est, &p);
    ob_reference_init(&c->ref, &p);
    ob_observers_init(&c->obs, &p, true);
    ob_adapt_init(&c->adapt, &p);
    ob_supervisor_init(&c->sup, &p);
    ob_law_init(&c->law, law, &p);
    ob_law_init(&c->fallback, OB_LAW_VFPI, &p);
    c->params_invalid = false;
    c->param_error_index = -1;
    c->gain_min_eig = 0.0f;
    (void)ob_core_set_params(c, &p);
}

bool ob_core_set_params(ob_core_t *c, const ob_params_t *params)
{
    bool ok;
    bool model_based;
    int16_t bad;
    ob_params_t p;
    if (is_active(c->sup.mode)) {
        return false; /* refused while ACTIVE/DEGRADED */
    }
    bad = ob_params_validate(params);
    if (bad < 0) {
        p = *params;
        ok = true;
    } else {
        ob_params_defaults(&p);
        ok = false;
    }
    c->params_invalid = !ok;
    c->param_error_index = bad;
    c->p = p;
    ob_estimator_configure(&c->est, &p);
    ob_reference_configure(&c->ref, &p);
    ob_observers_configure(&c->obs, &p);
    ob_adapt_configure(&c->adapt, &p);
    ob_supervisor_configure(&c->sup, &p);
    ob_law_configure(&c->law, &p);
    ob_law_configure(&c->fallback, &p);
    c->fallback.pend_ff = true;
    c->obs.enabled = c->law.uses_observers;
    c->u_max = p.u_max_v;
    c->du_max = p.u_rate_v_s * OB_H_S;
    c->v_null = p.valve_null_v;
    c->v_db2 = 0.5f * p.valve_deadband_v;
    c->v_comp = c->v_null != 0.0f || c->v_db2 != 0.0f;
    c->th4 = p.theta4;
    c->th5 = p.theta5 * p.f32_comp;
    c->th6 = p.theta6;
    if (c->law_name == OB_LAW_NRCDC) {
        c->m3_zeta = ob_choice(p.f32_mode) == OB_F32_ZETA_DOT;
    } else {
        c->m3_zeta = ob_choice(p.baseline_f32_mode) == OB_F32_ZETA_DOT;
    }
    c->gain_min_eig = ob_core_gain_check(c, false);
    model_based = c->law_name == OB_LAW_NRCDC || c->law_name == OB_LAW_FLC || c->law_name == OB_LAW_RFC ||
                  c->law_name == OB_LAW_FLCI || c->law_name == OB_LAW_RFCI;
    c->sup.params_ok = ok;
    c->sup.track_on = c->law_name < OB_LAW_EXCITE; /* an excitation plan tracks no reference */
    c->sup.gain_ok = c->gain_min_eig > 0.0f || !model_based;
    c->sup.cfg_bad = !(ok && c->sup.gain_ok);
    c->sup.g1_mid = c->est.g1; /* gain_check left the kinematics at stroke_at_l20_m: the test stroke's g1 */
    return ok && c->sup.gain_ok;
}

void ob_core_set_machine(ob_core_t *c, uint32_t machine_id)
{
    c->sup.machine_expect = machine_id;
    c->sup.machine_bound = true;
}

void ob_core_waive_test_stroke(ob_core_t *c)
{
    c->sup.test_ok = true;
}

/* core.py _enter_active: the table's ENTER_ACTIVE primes law, reference and observers */
static void enter_active(ob_core_t *c)
{
    ob_estimator_t *e = &c->est;
    if (!c->sup.enter_active) {
        return;
    }
    c->sup.enter_active = false;
    ob_law_reset(&c->law);
    ob_law_reset(&c->fallback);
    ob_reference_reset_to(&c->ref, e->beta, e->ground_slope);
    if (c->obs.enabled) {
        ob_observers_prime(&c->obs, e->beta_dot, e->x3, m2_idle(c),
                           ob_m3_model(e, c->th4, c->th5, c->th6, c->u_prev, c->m3_zeta));
    }
}

/* core.py Core.gain_check: the implemented error dynamics' Lambda over 21 stroke positions, each at its g1;
 * paper_form: eq. 29 as printed (theta1, no 1/g1, largest g1) */
float ob_core_gain_check(ob_core_t *c, bool paper_form)
{
    const ob_params_t *p = &c->p;
    ob_estimator_t *e = &c->est;
    float g1_max = 0.0f;
    float lam = 3.0e38f;
    float sf_max = OB_TWO_OVER_PI_F * p->sf_gain_s_rad; /* dSf/dx2 at x2 = 0 */
    int16_t i;
    const int16_t n = 21;
    for (i = 0; i < n; i++) {
        float g;
        float l;
        ob_estimator_kinematics(e, p->stroke_max_m * (float)i / (float)(n - 1));
        g = ob_fabsf(e->g1);
        if (g > g1_max) {
            g1_max = g;
        }
        l = ob_gain_check_impl(p->k1, p->k2, p->k3, p->theta2, p->theta3, p->sf_dmin, sf_max, g);
        if (l < lam) {
            lam = l;
        }
    }
    ob_estimator_kinematics(e, p->stroke_at_l20_m);
    if (paper_form) {
        return ob_gain_check(p->k1, p->k2, p->k3, p->theta1, p->theta3, p->sf_dmin, g1_max);
    }
    return lam;
}

void ob_reference_cfg_default(ob_reference_cfg_t *r, int16_t kind)
{
    r->kind = kind;
    r->amplitude_rad = 0.05f;
    r->freq_rad_s = 1.0f;
    r->phase_rad = 0.0f;
    r->t0_us = 0u;
    r->offset_rad = 0.0f;
    r->f0_hz = 0.05f;
    r->f1_hz = 1.0f;
    r->duration_s = 60.0f;
}

int16_t ob_core_set_reference(ob_core_t *c, const ob_reference_cfg_t *r)
{
    int16_t rc = ob_reference_set(&c->ref, r->kind, r->amplitude_rad, r->freq_rad_s, r->phase_rad, r->t0_us,
                                  r->offset_rad, r->f0_hz, r->f1_hz, r->duration_s);
    c->sup.terrain = c->ref.kind == OB_REF_TERRAIN;
    return rc;
}

bool ob_core_arm(ob_core_t *c)
{
    bool ok;
    if (c->params_invalid) {
        c->sup.arm_reason = OB_WHY_PARAMS;
        c->sup.refuse = OB_REFUSE_CALIBRATION;
        return false;
    }
    if (!c->sup.gain_ok) {
        c->sup.arm_reason = OB_WHY_GAIN;
        c->sup.refuse = OB_REFUSE_CALIBRATION;
        return false;
    }
    ok = ob_supervisor_arm(&c->sup);
    enter_active(c);
    return ok;
}

bool ob_core_reset(ob_core_t *c)
{
    bool was_safe = c->sup.mode == OB_MODE_SAFE;
    bool ok = ob_supervisor_reset(&c->sup);
    if (ok && was_safe) {
        ob_observers_reset(&c->obs, c->est.beta_dot, c->est.x3);
    }
    return ok;
}

void ob_core_disarm(ob_core_t *c)
{
    ob_supervisor_disarm(&c->sup);
}

void ob_core_note_overrun(ob_core_t *c, uint32_t missed_cycles)
{
    ob_supervisor_note_overrun(&c->sup, missed_cycles);
}

void ob_core_note_lateness(ob_core_t *c, uint32_t late_us)
{
    ob_supervisor_note_lateness(&c->sup, late_us);
}

/* the main-lift request (LIFT_REQ), as core.py _lift: RAISE from the tick the joint is blocked by SAFE, or by
 * STANDBY with the cab terminal silent, for OB_LIFT_RAISE_US, then HOLD; NONE otherwise */
static void ob_core_lift(ob_core_t *c, uint32_t now_us)
{
    const ob_supervisor_t *sup = &c->sup;
    if (sup->mode == OB_MODE_SAFE || (sup->mode == OB_MODE_STANDBY && sup->op_lost)) {
        if (!c->lift_on) {
            c->lift_on = true;
            c->lift_t0_us = now_us;
        }
        c->command.lift = (uint16_t)((now_us - c->lift_t0_us) < OB_LIFT_RAISE_US ? OB_LIFT_RAISE : OB_LIFT_HOLD);
    } else {
        c->lift_on = false;
        c->command.lift = OB_LIFT_NONE;
    }
}

/* the app caught an exception in this tick: latch SAFE (TICK_EXCEPTION) and make the outgoing command
 * neutral with the enable dropped, whatever state the interrupted tick left behind */
void ob_core_note_exception(ob_core_t *c, uint32_t now_us)
{
    ob_supervisor_t *sup = &c->sup;
    ob_supervisor_note_exception(sup, now_us);
    sup->u_sent = 0.0f;
    c->u_prev = 0.0f;
    c->command.u_v = 0.0f;
    c->command.enable = false;
    c->command.t_us = now_us;
    ob_core_lift(c, now_us);
    c->telemetry.t_us = now_us;
    c->telemetry.mode = sup->mode;
    c->telemetry.faults = sup->faults | sup->latched;
    c->telemetry.u_law_v = 0.0f;
    c->last_now_us = now_us;
}

/* may the external watchdog be serviced after this tick: STANDBY, ACTIVE or DEGRADED with no critical
 * monitor red (never in INIT or SAFE) */
bool ob_core_watchdog_ok(const ob_core_t *c)
{
    return ob_supervisor_watchdog_ok(&c->sup);
}

void ob_core_seed_nonce(ob_core_t *c, uint32_t seed)
{
    ob_nonce_seed(&c->nonce, seed);
}

/* core.py Core._refuse_reason: the code of a refused ARM/RESET the supervisor did not name, after the fact */
static uint16_t refuse_reason(const ob_core_t *c, int16_t req)
{
    if (req == OB_OP_ARM && (c->params_invalid || !c->sup.gain_ok)) {
        return OB_REFUSE_CALIBRATION;
    }
    if (c->sup.mode != (req == OB_OP_ARM ? OB_MODE_STANDBY : OB_MODE_SAFE)) {
        return OB_REFUSE_NOT_IN_THIS_MODE;
    }
    return OB_REFUSE_FAULT_PRESENT;
}

/* core.py Core.operator: a new OPERATOR_CMD frame; DISARM on every frame, ARM/RESET on an edge only */
void ob_core_operator(ob_core_t *c, uint32_t count, float request, float height_mode)
{
    int16_t req = (int16_t)request;
    int16_t hm = (int16_t)height_mode;
    int16_t prev = c->op_prev;
    c->op_count = count;
    if (hm != OB_OP_HEIGHT_KEEP) {
        int16_t kind = hm == OB_OP_HEIGHT_TERRAIN ? OB_REF_TERRAIN : OB_REF_HOLD;
        if (c->ref.kind != kind) {
            ob_reference_select(&c->ref, kind);
            c->sup.terrain = kind == OB_REF_TERRAIN;
        }
    }
    c->op_prev = req;
    if (req == OB_OP_DISARM) {
        ob_supervisor_disarm(&c->sup);
    } else if (prev >= 0 && req != prev && (req == OB_OP_ARM || req == OB_OP_RESET)) {
        bool ok;
        /* freshness first: the current operator nonce, once (nonce.py); refused and counted */
        if (!ob_nonce_use(&c->nonce, (uint32_t)c->inputs.op_nonce.value, c->inputs.op_request.t_us)) {
            c->op_refused = true;
            c->op_refuse = OB_REFUSE_NONCE;
            c->sup.arm_reason = req == OB_OP_ARM ? OB_WHY_NONCE_ARM : OB_WHY_NONCE_RESET;
            return;
        }
        c->sup.refuse = OB_REFUSE_NONE; /* the supervisor names this request's refusal, if it has one */
        ok = req == OB_OP_ARM ? ob_core_arm(c) : ob_core_reset(c);
        c->op_refused = !ok;
        if (ok) {
            c->op_refuse = OB_REFUSE_NONE;
        } else if (c->sup.refuse != OB_REFUSE_NONE) {
            c->op_refuse = (uint16_t)c->sup.refuse;
        } else {
            c->op_refuse = refuse_reason(c, req);
        }
    }
}

void ob_core_tick(ob_core_t *c, uint32_t now_us)
{
    ob_supervisor_t *sup = &c->sup;
    ob_estimator_t *est = &c->est;
    ob_observers_t *obs = &c->obs;
    ob_law_t *law = &c->law;
    ob_telemetry_t *tm = &c->telemetry;
    uint16_t mode;
    bool active;
    bool testing;
    bool drive;
    bool sat = false;
    float u;
    float um;
    float uo;
    sup->u_prev = c->u_prev;
    ob_supervisor_check_inputs(sup, &c->inputs, now_us);
    ob_estimator_update(est, &c->inputs);
    if (sup->waiting) {
        est->primed = false; /* the filters start again from the first real samples, not the records' defaults */
    }
    ob_supervisor_check_estimates(sup, est, now_us);
    enter_active(c); /* a test stroke that passed with ARM pending */
    ob_nonce_tick(&c->nonce, now_us);
    if (c->inputs.op_request.count != c->op_count) {
        ob_core_operator(c, c->inputs.op_request.count, c->inputs.op_request.value, c->inputs.op_height_mode.value);
    } else if (sup->op_lost) {
        c->op_prev = -1; /* the next frame after the loss only synchronises */
    }
    mode = sup->mode;
    ob_reference_update(&c->ref, now_us, est->beta, est->ground_slope, !(sup->tipl_bad || sup->tipr_bad));
    if (sup->press_lost) {
        c->obs_held = true; /* x3 is frozen or bad: hold the observers rather than feed them */
    } else if (c->obs_held) {
        c->obs_held = false;
        ob_observers_reprime(obs, est->beta_dot, est->x3); /* pressures back: restart from the measurements */
    } else {
        ob_observers_correct(obs, est->beta_dot, est->x3);
    }
    active = is_active(mode);
    if (c->adapt.gamma > 0.0f && active && obs->enabled && !sup->press_bad) {
        /* regressors of D2(k) are those of the stored m3(k-1): the applied u(k-1), this tick's pressures */
        ob_adapt_t *ad = &c->adapt;
        float up = c->u_prev;
        float f31 = up >= 0.0f ? est->f31_pos : est->f31_neg;
        float rate = c->m3_zeta ? est->zeta_dot : est->beta_dot;
        ob_adapt_step(ad, obs->d2, ad->th4n * f31 * up, -ad->th5n * est->c32 * est->g1 * rate);
        c->th4 = law->th4 = ad->th4;
        c->th5 = law->th5 = ad->th5;
    }
    if (active && sup->press_bad && law->uses_pressures) {
        law = &c->fallback;
    }
    testing = mode == OB_MODE_TEST;
    u = active ? ob_law_update(law, est, &c->ref, obs) : (testing ? sup->ts_u : 0.0f);
    if (!ob_isfinite(u)) {
        ob_supervisor_note_nonfinite(sup, now_us);
        ob_observers_reset(obs, 0.0f, 0.0f);
        mode = sup->mode;
        active = false;
        testing = false;
        u = 0.0f;
    }
    /* saturation, rate limit, mode override */
    um = c->u_max;
    if (u > um) {
        u = um;
        sat = true;
    } else if (u < -um) {
        u = -um;
        sat = true;
    }
    drive = active || testing;
    if (!drive) {
        u = 0.0f; /* safe state: neutral, enable dropped */
    } else {
        float du = u - c->u_prev;
        float dm = c->du_max;
        if (du > dm) {
            u = c->u_prev + dm;
        } else if (du < -dm) {
            u = c->u_prev - dm;
        }
    }
    ob_law_post(law, u, sat);
    if (obs->enabled) {
        ob_observers_store(obs, active ? law->m2 : m2_idle(c), ob_m3_model(est, c->th4, c->th5, c->th6, u, c->m3_zeta));
    }
    c->u_prev = u;
    /* valve null and deadband (overlap) compensation: the one place the command handed out is formed */
    uo = u;
    if (drive && c->v_comp) {
        float db2 = c->v_db2;
        if (u > OB_VALVE_LIN_V) {
            uo = u + db2;
        } else if (u < -OB_VALVE_LIN_V) {
            uo = u - db2;
        } else {
            uo = u * (1.0f + db2 / OB_VALVE_LIN_V);
        }
        uo += c->v_null;
        if (uo > um) {
            uo = um;
        } else if (uo < -um) {
            uo = -um;
        }
    }
    c->command.u_v = uo;
    c->command.enable = drive;
    c->command.t_us = now_us;
    ob_core_lift(c, now_us);
    sup->u_sent = drive ? uo : 0.0f; /* what the spool is told: the motion monitor's model input */
    sup->x1d_prev = c->ref.r0;
    c->tick_count += 1u; /* modular */
    tm->t_us = now_us;
    tm->mode = mode;
    tm->faults = sup->faults | sup->latched;
    tm->beta_rad = est->beta;
    tm->vartheta_rad = est->vartheta;
    tm->zeta_rad = est->zeta;
    tm->zeta_dot_rad_s = est->zeta_dot;
    tm->x1d_rad = c->ref.r0;
    tm->x3_n_kgm2 = est->x3;
    tm->d1_hat_rad_s2 = obs->d1;
    tm->d2_hat_n_kgm2_s = obs->d2;
    tm->u_law_v = u;
    tm->saturated = sat;
    tm->ground_angle_rad = est->ground_angle;
    tm->tick_count = c->tick_count;
    tm->op_refused = c->op_refused;
    tm->refuse_reason = c->op_refuse;
    tm->test_stroke = (uint16_t)sup->ts_result;
    tm->op_nonce = c->nonce.current;
    tm->nonce_refusals = c->nonce.refusals;
    c->last_now_us = now_us;
}
