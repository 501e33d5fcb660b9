/* laws.py: NRCDC and FLC (eq. 20-27 corrected), RFC, VFPI, FLC-i/RFC-i (integral of z1) behind one
 * update/post; fmath.py helpers. */
#include "ob_laws.h"
#include "ob_fmath.h"
#include "ob_records.h" /* OB_H_S */

float ob_sf(float x2, float c)
{
    return OB_TWO_OVER_PI_F * ob_atanf(c * x2); /* Sf, model_notes #27 */
}

float ob_dsf(float x2, float c)
{
    float cx = c * x2;
    return OB_TWO_OVER_PI_F * c / (1.0f + cx * cx);
}

/* m2 of eq. 16 (model part): g1 x3 - th1 x1 - th2 x2 - th3 Sf */
float ob_m2_model(const ob_estimator_t *est, float th1, float th2, float th3, float s)
{
    return est->g1 * est->x3 - th1 * est->beta - th2 * est->beta_dot - th3 * s;
}

/* m3 = th4 f31(sign u) u - th5 f32 - th6 f33 (eq. 16), with the applied u */
float ob_m3_model(const ob_estimator_t *est, float th4, float th5, float th6, float u, bool zeta_f32)
{
    float f31 = u >= 0.0f ? est->f31_pos : est->f31_neg;
    float rate = zeta_f32 ? est->zeta_dot : est->beta_dot;
    return th4 * f31 * u - th5 * est->c32 * est->g1 * rate - th6 * est->f33;
}

/* eigenvalues of a symmetric 3x3 (trigonometric method): the smallest */
static float eig3sym_min(float a11, float a12, float a13, float a22, float a23, float a33)
{
    float p1 = a12 * a12 + a13 * a13 + a23 * a23;
    float q = (a11 + a22 + a33) / 3.0f;
    float p2;
    float p;
    float b11;
    float b22;
    float b33;
    float b12;
    float b13;
    float b23;
    float detb;
    float r;
    float phi;
    if (p1 == 0.0f) {
        float m = a11 < a22 ? a11 : a22;
        return m < a33 ? m : a33;
    }
    p2 = (a11 - q) * (a11 - q) + (a22 - q) * (a22 - q) + (a33 - q) * (a33 - q) + 2.0f * p1;
    p = ob_sqrtf(p2 / 6.0f); /* > 0: p1 > 0 */
    b11 = (a11 - q) / p;
    b22 = (a22 - q) / p;
    b33 = (a33 - q) / p;
    b12 = a12 / p;
    b13 = a13 / p;
    b23 = a23 / p;
    detb = b11 * (b22 * b33 - b23 * b23) - b12 * (b12 * b33 - b23 * b13) + b13 * (b12 * b23 - b22 * b13);
    r = detb / 2.0f;
    r = ob_satf(r, 1.0f);
    phi = ob_acosf(r) / 3.0f;
    return q + 2.0f * p * ob_cosf(phi + 2.0f * OB_PI_F / 3.0f);
}

float ob_gain_check(float k1, float k2, float k3, float theta_a, float theta3, float sf_dmin, float g1_max)
{
    float n = ob_fabsf(k1 + k2 - theta_a - theta3 * sf_dmin); /* eq. 29 Lambda */
    return eig3sym_min(k1, -0.5f, 0.0f, k2 - 0.5f, -0.5f * g1_max, 0.5f * (2.0f * k3 - n - 1.0f));
}

/* fmath.gain_check_impl: Lambda of the implemented error dynamics at one g1 (with the 1/g1 of #25) */
float ob_gain_check_impl(float k1, float k2, float k3, float theta2, float theta3, float sf_dmin, float sf_dmax,
                         float g1)
{
    float base = k1 + k2 - theta2;
    float na = ob_fabsf(base - theta3 * sf_dmin);
    float nb = ob_fabsf(base - theta3 * sf_dmax);
    float n = (na > nb ? na : nb) / ob_fabsf(g1);
    return eig3sym_min(k1, -0.5f, 0.0f, k2 - 0.5f, -0.5f * g1, 0.5f * (2.0f * k3 - n - 1.0f));
}

void ob_law_configure(ob_law_t *l, const ob_params_t *p)
{
    l->u_max = p->u_max_v;
    l->th1 = p->theta1;
    l->th2 = p->theta2;
    l->th3 = p->theta3;
    l->th4 = p->theta4;
    l->th5 = p->theta5 * p->f32_comp; /* f32 compensated by a fraction (never over: see params) */
    l->th6 = p->theta6;
    l->c_sf = p->sf_gain_s_rad;
    l->k1 = p->k1;
    l->k2 = p->k2;
    l->k3 = p->k3;
    l->zeta_f32 = ob_choice(p->baseline_f32_mode) == OB_F32_ZETA_DOT;
    if (l->with_obs) {
        l->zeta_f32 = ob_choice(p->f32_mode) == OB_F32_ZETA_DOT;
    }
    l->wi = l->integral ? p->int_wi_rad_s : 0.0f;
    if (l->integral) { /* laws.py Integral.configure: |wi chi| <= int_max */
        l->integ_max = p->int_max_rad / (l->wi > 1e-3f ? l->wi : 1e-3f);
    }
    if (l->name == OB_LAW_VFPI) {
        l->kp = p->vfpi_kp;
        l->ki = p->vfpi_ki;
        l->kf = p->vfpi_kf;
        l->pend_ff = ob_choice(p->vfpi_pendulum_ff) == 1;
        l->integ_max = p->u_max_v / (l->ki > 1e-3f ? l->ki : 1e-3f); /* laws.py configure: designed range */
    }
}

void ob_law_init(ob_law_t *l, int16_t name, const ob_params_t *p)
{
    const float steps[4] = {0.0f, 0.0f, 0.0f, 0.0f};
    l->name = name;
    l->with_obs = name == OB_LAW_NRCDC;
    l->uses_observers = l->with_obs;
    l->uses_pressures = name != OB_LAW_VFPI && name != OB_LAW_EXCITE;
    l->m2 = 0.0f;
    l->kp = l->ki = l->kf = 0.0f;
    l->pend_ff = false;
    l->integ = l->e = l->u_unsat = l->integ_max = 0.0f;
    l->integral = name == OB_LAW_FLCI || name == OB_LAW_RFCI;
    l->wi = 0.0f;
    ob_law_configure(l, p);
    if (name == OB_LAW_EXCITE) {
        (void)ob_excite_set_plan(l, OB_EXC_PRBS, 40.0f, 1.0f, 4.0f, 0.0f, steps, 1, 2.0f, 60.0f, 0.3f, 1, 0.05f,
                                 3.0f, 0.5f);
    }
}

void ob_law_reset(ob_law_t *l)
{
    if (l->name == OB_LAW_VFPI || l->integral) {
        l->integ = 0.0f;
    } else if (l->name == OB_LAW_EXCITE) {
        ob_excite_reset(l);
    }
}

/* Backstepping: NRCDC (with_obs) and FLC */
static float backstepping_update(ob_law_t *l, const ob_estimator_t *est, const ob_reference_t *ref,
                                 const ob_observers_t *obs)
{
    float x1 = est->beta;
    float x2 = est->beta_dot;
    float x3 = est->x3;
    float g1 = est->g1;
    float zd = est->zeta_dot;
    float th1 = l->th1;
    float th2 = l->th2;
    float th3 = l->th3;
    float k1 = l->k1;
    float k2 = l->k2;
    float d1;
    float d1dot;
    float d2;
    float xs;
    float s;
    float sd;
    float r1;
    float r2;
    float z1;
    float z2;
    float m2;
    float x2dot_hat;
    float x2eq_dot;
    float n;
    float inv_g1;
    float alpha2;
    float x2eq_ddot;
    float xs_dot;
    float ndot;
    float alpha2c_dot;
    float z3;
    float rate;
    float f32v;
    float num;
    float f31;
    if (l->with_obs) {
        d1 = obs->d1;
        d1dot = obs->d1dot;
        d2 = obs->d2;
    } else {
        d1 = d1dot = d2 = 0.0f;
    }
    xs = l->zeta_f32 ? zd : x2;
    s = ob_sf(xs, l->c_sf);
    sd = ob_dsf(xs, l->c_sf);
    r1 = ref->r1;
    r2 = ref->r2;
    z1 = x1 - ref->r0;                       /* eq. 20-21 (#22; FLC-i: x2eq = x1d' - k1 (z1 + wi chi)) */
    m2 = ob_m2_model(est, th1, th2, th3, s); /* eq. 16 model part */
    l->m2 = m2;
    x2dot_hat = m2 + d1;
    if (l->integral) {
        float kwi = k1 * l->wi;
        l->e = -z1;
        z2 = x2 - r1 + k1 * z1 + kwi * l->integ;
        x2eq_dot = r2 - k1 * (x2 - r1) - kwi * z1;
        x2eq_ddot = ref->r3 - k1 * (x2dot_hat - r2) - kwi * (x2 - r1);
    } else {
        z2 = x2 - r1 + k1 * z1;
        x2eq_dot = r2 - k1 * (x2 - r1);
        x2eq_ddot = ref->r3 - k1 * (x2dot_hat - r2); /* eq. 26 corrected (#25, #6) */
    }
    n = x2eq_dot + th1 * x1 + th2 * x2 + th3 * s - d1 - k2 * z2; /* eq. 23 */
    inv_g1 = 1.0f / g1;                                          /* g1 >= OB_G1_MIN_M (estimation) */
    alpha2 = n * inv_g1;
    /* d/dt th3 Sf(xs) = th3 Sf'(xs) xs': with the fix xs = zeta_dot, xs' = zeta'' = x2' hat - vartheta'' */
    xs_dot = l->zeta_f32 ? x2dot_hat - est->vartheta_ddot : x2dot_hat;
    ndot = (x2eq_ddot + th1 * x2 + th2 * x2dot_hat + th3 * sd * xs_dot - d1dot) - k2 * (x2dot_hat - x2eq_dot);
    alpha2c_dot = (ndot - n * est->dg1 * zd * inv_g1) * inv_g1;
    z3 = x3 - alpha2;
    rate = l->zeta_f32 ? zd : x2; /* eq. 27, f31 branch by sign(u_a + u_s) (#13) */
    f32v = est->c32 * g1 * rate;
    num = l->th5 * f32v + l->th6 * est->f33 - d2 + alpha2c_dot - l->k3 * z3;
    f31 = num >= 0.0f ? est->f31_pos : est->f31_neg; /* >= fmin > 0 */
    l->u_unsat = num / (l->th4 * f31);
    return l->u_unsat;
}

static float rfc_update(ob_law_t *l, const ob_estimator_t *est, const ob_reference_t *ref)
{
    float x1 = est->beta;
    float x2 = est->beta_dot;
    float g1 = est->g1;
    float z1 = x1 - ref->r0;
    float z2;
    float alpha2;
    float z3;
    float num;
    float f31;
    float xs;
    if (l->integral) {
        l->e = -z1;
        z2 = x2 - ref->r1 + l->k1 * z1 + l->k1 * l->wi * l->integ;
    } else {
        z2 = x2 - ref->r1 + l->k1 * z1;
    }
    alpha2 = -l->k2 * z2 / g1;
    z3 = est->x3 - alpha2;
    num = -l->k3 * z3;
    f31 = num >= 0.0f ? est->f31_pos : est->f31_neg;
    xs = l->zeta_f32 ? est->zeta_dot : x2;
    l->m2 = ob_m2_model(est, l->th1, l->th2, l->th3, ob_sf(xs, l->c_sf));
    l->u_unsat = num / (l->th4 * f31);
    return l->u_unsat;
}

static float vfpi_update(ob_law_t *l, const ob_estimator_t *est, const ob_reference_t *ref)
{
    float e = ref->r0 - est->beta;
    float ff = l->pend_ff ? ref->r1 - est->vartheta_dot : ref->r1;
    float u;
    l->e = e;
    u = l->kp * e + l->ki * (l->integ + OB_H_S * e) + l->kf * ff;
    l->u_unsat = u;
    l->m2 = ob_m2_model(est, l->th1, l->th2, l->th3, 0.0f); /* observer input only (DEGRADED fallback) */
    return u;
}


float ob_law_update(ob_law_t *l, const ob_estimator_t *est, const ob_reference_t *ref, const ob_observers_t *obs)
{
    if (l->name == OB_LAW_NRCDC || l->name == OB_LAW_FLC || l->name == OB_LAW_FLCI) {
        return backstepping_update(l, est, ref, obs);
    }
    if (l->name == OB_LAW_RFC || l->name == OB_LAW_RFCI) {
        return rfc_update(l, est, ref);
    }
    if (l->name == OB_LAW_VFPI) {
        return vfpi_update(l, est, ref);
    }
    return ob_excite_update(l, est);
}

void ob_law_post(ob_law_t *l, float u_applied, bool saturated)
{
    (void)u_applied;
    if (l->name == OB_LAW_VFPI) {
        float e = l->e;
        /* conditional integration: freeze while saturated in the direction of e */
        if (!(saturated && ((l->u_unsat > 0.0f) == (e > 0.0f)))) {
            l->integ = ob_satf(l->integ + OB_H_S * e, l->integ_max);
        }
    } else if (l->integral) {
        float e = l->e;
        /* laws.py Integral.post: chi' = z1 = -e drives u towards sign(e); freeze while saturated that way */
        if (!(saturated && ((l->u_unsat > 0.0f) == (e > 0.0f)))) {
            l->integ = ob_satf(l->integ - OB_H_S * e, l->integ_max);
        }
    }
}
