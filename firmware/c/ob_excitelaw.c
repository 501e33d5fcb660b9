/* excitelaw.py: bench identification excitation on a hold loop on the joint angle. */
#include "ob_excitelaw.h"
#include "ob_laws.h"
#include "ob_fmath.h"
#include "ob_records.h" /* OB_H_S */

static int32_t ticks_of(float s) /* round(s / H_S) for 0 <= s < 2e6 s */
{
    float t = s * 1000.0f;
    if (!(t > 0.0f)) {
        return 0;
    }
    if (t > 2.0e9f) {
        t = 2.0e9f;
    }
    return (int32_t)(t + 0.5f);
}

int16_t ob_excite_set_plan(ob_law_t *l, int16_t kind, float kp_v_rad, float amplitude_v, float u_limit_v,
                           float hold_rad, const float steps_rad[4], int16_t n_steps, float settle_s,
                           float duration_s, float bit_s, int32_t seed, float f0_hz, float f1_hz, float taper_s)
{
    ob_excite_t *x = &l->ex;
    int16_t i;
    float st[4];
    int32_t v;
    if (kind < OB_EXC_PRBS || kind > OB_EXC_RAMP) {
        return 1;
    }
    if (n_steps < 1 || n_steps > 4) {
        return 2;
    }
    for (i = 0; i < 4; i++) {
        st[i] = steps_rad[i < n_steps ? i : n_steps - 1];
    }
    x->kind = kind;
    x->kp = kp_v_rad;
    x->amp = amplitude_v;
    x->u_lim = u_limit_v;
    x->hold = hold_rad;
    x->s0 = st[0];
    x->s1 = st[1];
    x->s2 = st[2];
    x->s3 = st[3];
    x->n_steps = n_steps;
    x->settle = ticks_of(settle_s);
    v = ticks_of(duration_s);
    x->run = v > 1 ? v : 1;
    v = ticks_of(bit_s);
    x->bit_ticks = v > 1 ? v : 1;
    v = ticks_of(taper_s);
    x->taper = v > 1 ? v : 1;
    v = seed % 511;
    if (v < 0) {
        v += 511;
    }
    x->seed_state = (uint16_t)(v + 1); /* nonzero 9-bit state */
    x->f0 = f0_hz;
    x->g = (f1_hz > f0_hz && f0_hz > 0.0f) ? ob_expm1f(ob_logf(f1_hz / f0_hz) / (float)x->run) : 0.0f;
    x->f_mul = 1.0f + x->g;
    ob_excite_reset(l);
    return 0;
}

void ob_excite_reset(ob_law_t *l)
{
    ob_excite_t *x = &l->ex;
    x->k = 0;
    x->lfsr = x->seed_state;
    x->bit = (x->lfsr & 1u) != 0u ? 1.0f : -1.0f;
    x->f = x->f0;
    x->f_lo = 0.0f;
    x->phase = 0.0f;
    x->phase_lo = 0.0f;
    x->done = false;
    x->u_exc = 0.0f;
}


/* hi + lo += x as a compensated sum (Fast2Sum, |hi| >= |x|; exact with IEEE ops, no contraction):
 * Python accumulates the chirp's frequency and phase in double over up to 10^5 ticks */
static void comp_add(float *hi, float *lo, float x)
{
    float y = x + *lo;
    float s = *hi + y;
    *lo = y - (s - *hi);
    *hi = s;
}

float ob_excite_update(ob_law_t *l, const ob_estimator_t *est)
{
    ob_excite_t *x = &l->ex;
    int32_t k = x->k;
    int32_t j = k - x->settle;
    float off = x->s0;
    float exc = 0.0f;
    float u;
    float lim;
    if (k <= x->settle + x->run) { /* saturating tick counter: j stays >= run once the run is over */
        x->k = k + 1;
    }
    if (j >= 0) {
        if (j < x->run) {
            int32_t i = (j * x->n_steps) / x->run;
            off = i == 0 ? x->s0 : (i == 1 ? x->s1 : (i == 2 ? x->s2 : x->s3));
            if (x->kind == OB_EXC_PRBS) {
                if (j % x->bit_ticks == 0 && j > 0) {
                    uint16_t s = x->lfsr;
                    uint16_t fb = (uint16_t)(((s >> 8) ^ (s >> 4)) & 1u); /* taps 9 and 5 */
                    s = (uint16_t)(((uint16_t)(s << 1) | fb) & 0x1FFu);
                    x->lfsr = s;
                    x->bit = (s & 1u) != 0u ? 1.0f : -1.0f;
                }
                exc = x->amp * x->bit;
            } else if (x->kind == OB_EXC_CHIRP) {
                const float c = OB_TWO_PI_F * OB_H_S;
                comp_add(&x->phase, &x->phase_lo, c * x->f + c * x->f_lo);
                if (x->phase + x->phase_lo > OB_TWO_PI_F) {
                    comp_add(&x->phase, &x->phase_lo, -OB_TWO_PI_F);
                    comp_add(&x->phase, &x->phase_lo, 1.7484556e-7f); /* OB_TWO_PI_F - 2 pi */
                }
                comp_add(&x->f, &x->f_lo, x->f * x->g + x->f_lo * x->g); /* f *= f_mul */
                exc = x->amp * ob_sinf(x->phase + x->phase_lo);
            } else {
                exc = x->run > 1 ? x->amp * (2.0f * (float)j / (float)(x->run - 1) - 1.0f) : 0.0f;
            }
            {
                int32_t w = j < x->run - 1 - j ? j : x->run - 1 - j;
                if (w < x->taper && x->kind != OB_EXC_RAMP) {
                    exc *= (float)w / (float)x->taper;
                }
            }
        } else {
            off = x->n_steps == 1 ? x->s0 : (x->n_steps == 2 ? x->s1 : (x->n_steps == 3 ? x->s2 : x->s3));
            x->done = true;
        }
    }
    x->u_exc = exc;
    u = x->kp * (x->hold + off - est->zeta) + exc;
    lim = x->u_lim;
    if (u > lim) {
        u = lim;
    } else if (u < -lim) {
        u = -lim;
    }
    l->m2 = 0.0f;
    return u;
}
