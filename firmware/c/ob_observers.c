/* observers.py: FTDO (eq. 18 corrected, implicit or explicit Euler) or linear ESO for D1, D1', D2. */
#include "ob_observers.h"
#include "ob_estimation.h" /* ob_limits_t: the designed ranges */
#include "ob_fmath.h"
#include "ob_records.h" /* OB_H_S */

static float sgn(float x)
{
    return x > 0.0f ? 1.0f : (x < 0.0f ? -1.0f : 0.0f);
}

void ob_observers_init(ob_observers_t *o, const ob_params_t *p, bool enabled)
{
    o->enabled = enabled;
    o->z0 = o->z1 = o->z2 = o->z3 = o->z4 = 0.0f;
    o->m2 = o->m3 = 0.0f;
    o->d1 = o->d1dot = o->d2 = 0.0f;
    o->e0 = o->e3 = o->y2_last = o->y3_last = 0.0f;
    ob_observers_configure(o, p);
}

void ob_observers_configure(ob_observers_t *o, const ob_params_t *p)
{
    o->kind = ob_choice(p->observer);
    if (ob_choice(p->ftdo_paper_gains) == 1) {
        o->a1 = 1000.0f;
        o->a2 = 200.0f;
        o->a3 = 150.0f;
        o->a4 = 1000.0f;
        o->a5 = 120.0f;
    } else { /* Levant's scaling */
        o->a1 = 2.0f * ob_cbrtf(p->ftdo_l1);
        o->a2 = 1.5f * ob_sqrtf(p->ftdo_l1);
        o->a3 = 1.1f * p->ftdo_l1;
        o->a4 = 1.5f * ob_sqrtf(p->ftdo_l2);
        o->a5 = 1.1f * p->ftdo_l2;
    }
    o->b1 = o->a2 * ob_sqrtf(o->a1);
    o->n_iter = ob_choice(p->ftdo_newton_iter); /* 1 .. 12 by the parameter range */
    o->w1 = p->eso_w1_rad_s;
    o->w2 = p->eso_w2_rad_s;
    o->d1_max = p->d1_max;
    o->d2_max = p->d2_max;
    { /* designed ranges of the estimates (the reasons: observers.py configure) */
        ob_limits_t lim;
        float e3;
        ob_limits_init(&lim, p);
        e3 = 2.0f * (lim.m3 + o->d2_max) / o->a4; /* a4 > 0 by the parameter ranges */
        o->y2_lim = lim.bd;
        o->y3_lim = lim.x3 + e3 * e3;
        o->z2_lim = 10.0f * o->a3;
    }
}

/* the output states at the measurements: errors zero (observers.py _at) */
static void observers_at(ob_observers_t *o, float y2, float y3)
{
    o->z0 = o->y2_last = y2;
    o->z3 = o->y3_last = y3;
    o->e0 = o->e3 = 0.0f;
}

void ob_observers_reset(ob_observers_t *o, float y2, float y3)
{
    observers_at(o, y2, y3);
    o->z1 = o->z2 = o->z4 = 0.0f;
    o->m2 = o->m3 = 0.0f;
    o->d1 = o->d1dot = o->d2 = 0.0f;
}

/* reprime: pressures back after a loss (issue 12 item 7); the output states restart from the
 * measurements, the disturbance estimates are kept */
void ob_observers_reprime(ob_observers_t *o, float y2, float y3)
{
    observers_at(o, y2, y3);
}

void ob_observers_prime(ob_observers_t *o, float y2, float y3, float m2, float m3)
{
    observers_at(o, y2, y3);
    o->z1 = o->d1 = ob_satf(-m2, o->d1_max);
    o->z4 = o->d2 = ob_satf(-m3, o->d2_max);
    o->z2 = o->d1dot = 0.0f;
    o->m2 = m2;
    o->m3 = m3;
}

static void observers_implicit(ob_observers_t *o, float y2, float y3)
{
    const float h = OB_H_S;
    float a1 = o->a1;
    float b1 = o->b1;
    float a3 = o->a3;
    /* E = z0(k-1) + h m2 + h z1 + h^2 z2 - y2(k) in the error form: e0 + (y2(k-1) - y2(k)) + ... */
    float s;
    float big_e = o->e0 + (o->y2_last - y2) + h * o->m2 + h * o->z1 + h * h * o->z2;
    float ae = ob_fabsf(big_e);
    float h3a3 = h * h * h * a3; /* a3 >= 1.1e-6 by the parameter ranges */
    float sg;
    float p13;
    float p23;
    float p12;
    float z1;
    float z2;
    float z4;
    float a4;
    float a5;
    float h2a5;
    if (ae <= h3a3) { /* e = 0: the sign is set-valued */
        sg = big_e / h3a3;
        p13 = 0.0f;
        p23 = 0.0f;
        s = 0.0f;
    } else {
        float c = ae - h3a3;
        float ca = h * a1;
        float cb = h * h * b1;
        float s2;
        float s3;
        int16_t i;
        sg = big_e > 0.0f ? 1.0f : -1.0f;
        /* s^3 + ca s^2 + cb s = c, s = |e|^(1/3): Newton from above, fixed count */
        s = ob_cbrtf(c);
        s2 = ob_sqrtf(c / ca);
        if (s2 < s) {
            s = s2;
        }
        s3 = c / cb;
        if (s3 < s) {
            s = s3;
        }
        for (i = o->n_iter; i > 0; i--) {
            float f = ((s + ca) * s + cb) * s - c;
            s -= f / ((3.0f * s + 2.0f * ca) * s + cb); /* derivative >= cb > 0 for s >= 0 */
        }
        if (s < 0.0f) {
            s = 0.0f;
        }
        p13 = s * sg;
        p23 = s * s * sg;
    }
    z2 = o->z2 - h * a3 * sg;
    z1 = o->z1 + h * (-b1 * p13 + z2);
    o->e0 = p23 * s; /* e(k) = sg s^3: z0(k) - y2(k) of the update z0 += h (-a1 p23 + z1 + m2) */
    o->z0 = y2 + o->e0;
    o->z1 = z1;
    o->z2 = z2;
    /* D2 observer, closed form */
    a4 = o->a4;
    a5 = o->a5;
    big_e = o->e3 + (o->y3_last - y3) + h * o->m3 + h * o->z4;
    ae = ob_fabsf(big_e);
    h2a5 = h * h * a5;
    if (ae <= h2a5) {
        sg = big_e / h2a5;
        p12 = 0.0f;
        s = 0.0f;
    } else {
        float c = ae - h2a5;
        float aa = h * a4;
        sg = big_e > 0.0f ? 1.0f : -1.0f;
        s = 2.0f * c / (aa + ob_sqrtf(aa * aa + 4.0f * c));
        p12 = s * sg;
    }
    z4 = o->z4 - h * a5 * sg;
    o->e3 = p12 * s; /* e(k) = sg s^2: z3(k) - y3(k) of the update z3 += h (-a4 p12 + z4 + m3) */
    o->z3 = y3 + o->e3;
    o->z4 = z4;
}

static float pow23(float x) /* |x|^(2/3) */
{
    float c = ob_cbrtf(ob_fabsf(x));
    return c * c;
}

static void observers_explicit(ob_observers_t *o, float y2, float y3)
{
    const float h = OB_H_S;
    float e0 = o->z0 - y2;
    float w0 = -o->a1 * pow23(e0) * sgn(e0) + o->z1;
    float d = o->z1 - w0;
    float w1 = -o->a2 * ob_sqrtf(ob_fabsf(d)) * sgn(d) + o->z2;
    float z2dot = -o->a3 * sgn(o->z2 - w1);
    float e3;
    float w3;
    float z4dot;
    o->z0 += h * (w0 + o->m2);
    o->z1 += h * w1;
    o->z2 += h * z2dot;
    e3 = o->z3 - y3;
    w3 = -o->a4 * ob_sqrtf(ob_fabsf(e3)) * sgn(e3) + o->z4;
    z4dot = -o->a5 * sgn(o->z4 - w3);
    o->z3 += h * (w3 + o->m3);
    o->z4 += h * z4dot;
}

static void observers_eso(ob_observers_t *o, float y2, float y3)
{
    const float h = OB_H_S;
    float w = o->w1;
    float e = y2 - o->z0;
    float z0 = o->z0 + h * (o->m2 + o->z1 + 3.0f * w * e);
    float z1 = o->z1 + h * (o->z2 + 3.0f * w * w * e);
    o->z2 += h * (w * w * w * e);
    o->z0 = z0;
    o->z1 = z1;
    w = o->w2;
    e = y3 - o->z3;
    o->z3 += h * (o->m3 + o->z4 + 2.0f * w * e);
    o->z4 += h * (w * w * e);
}

void ob_observers_correct(ob_observers_t *o, float y2, float y3)
{
    float d1;
    float d2;
    if (!o->enabled) {
        return;
    }
    if (o->kind == OB_OBS_FTDO_IMPLICIT) {
        observers_implicit(o, y2, y3);
    } else if (o->kind == OB_OBS_ESO) {
        observers_eso(o, y2, y3);
    } else if (o->kind == OB_OBS_FTDO_EXPLICIT) {
        observers_explicit(o, y2, y3);
    }
    if (o->kind != OB_OBS_FTDO_IMPLICIT) { /* the explicit forms carry z0, z3: their errors follow */
        o->e0 = o->z0 - y2;
        o->e3 = o->z3 - y3;
    }
    if (ob_fabsf(o->z0) > o->y2_lim) {
        o->z0 = ob_satf(o->z0, o->y2_lim);
        o->e0 = o->z0 - y2;
    }
    if (ob_fabsf(o->z3) > o->y3_lim) {
        o->z3 = ob_satf(o->z3, o->y3_lim);
        o->e3 = o->z3 - y3;
    }
    o->y2_last = y2;
    o->y3_last = y3;
    o->z2 = ob_satf(o->z2, o->z2_lim);
    d1 = o->z1 = ob_satf(o->z1, o->d1_max);
    d2 = o->z4 = ob_satf(o->z4, o->d2_max);
    o->d1 = d1;
    o->d1dot = o->z2;
    o->d2 = d2;
}

void ob_observers_store(ob_observers_t *o, float m2, float m3)
{
    o->m2 = m2;
    o->m3 = m3;
}
