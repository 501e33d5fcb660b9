/* reference.py: x1d and its first three derivatives (Hypothesis 2, model_notes #16). */
#include "ob_reference.h"
#include "ob_fmath.h"
#include "ob_records.h" /* OB_H_S */

static void prefilter3_set_bandwidth(ob_prefilter3_t *f, float w)
{
    f->w = w;
    f->c0 = w * w * w;
    f->c1 = 3.0f * w * w;
    f->c2 = 3.0f * w;
}

static void prefilter3_reset(ob_prefilter3_t *f, float x)
{
    f->x = x;
    f->v = f->a = f->j = 0.0f;
}

static void prefilter3_step(ob_prefilter3_t *f, float r)
{
    float j = f->c0 * (r - f->x) - f->c1 * f->v - f->c2 * f->a;
    f->j = j;
    f->a += OB_H_S * j;
    f->v += OB_H_S * f->a;
    f->x += OB_H_S * f->v;
}

void ob_reference_init(ob_reference_t *r, const ob_params_t *p)
{
    prefilter3_set_bandwidth(&r->pf, p->ref_prefilter_rad_s);
    prefilter3_reset(&r->pf, 0.0f);
    r->kind = OB_REF_HOLD;
    r->amp = r->w = r->phase = r->offset = 0.0f;
    r->f0 = r->f1 = 0.0f;
    r->dur = 1.0f;
    r->t0_us = 0;
    r->slope_lpf = 0.0f;
    r->r0 = r->r1 = r->r2 = r->r3 = 0.0f;
    r->primed = false;
    ob_reference_configure(r, p);
}

void ob_reference_configure(ob_reference_t *r, const ob_params_t *p)
{
    prefilter3_set_bandwidth(&r->pf, p->ref_prefilter_rad_s);
    r->lpf_a = -ob_expm1f(-p->terrain_lpf_rad_s * OB_H_S); /* 1 - exp(-w h), without the cancellation */
    r->r_max = p->ref_max_rad;
}

int16_t ob_reference_set(ob_reference_t *r, int16_t kind, float amplitude_rad, float freq_rad_s, float phase_rad,
                         uint32_t t0_us, float offset_rad, float f0_hz, float f1_hz, float duration_s)
{
    if (kind < OB_REF_HOLD || kind > OB_REF_TERRAIN) {
        return 1;
    }
    if (!ob_isfinite(amplitude_rad) || !ob_isfinite(freq_rad_s) || !ob_isfinite(offset_rad)) {
        return 2;
    }
    if (ob_fabsf(amplitude_rad) + ob_fabsf(offset_rad) > r->r_max) {
        return 3;
    }
    if (kind == OB_REF_SINE && ob_fabsf(freq_rad_s) > r->pf.w) { /* reference.py set: the designed range */
        return 4;
    }
    r->kind = kind;
    r->amp = amplitude_rad;
    r->w = freq_rad_s;
    r->phase = phase_rad;
    r->t0_us = t0_us;
    r->offset = offset_rad;
    r->f0 = f0_hz;
    r->f1 = f1_hz;
    r->dur = duration_s > 1e-3f ? duration_s : 1e-3f;
    r->primed = false;
    return 0;
}

void ob_reference_reset_to(ob_reference_t *r, float beta, float ground_slope)
{
    prefilter3_reset(&r->pf, beta);
    r->slope_lpf = ground_slope;
    r->primed = true;
}

/* reference.py Reference.select: in the tick; the prefilter goes on from where the reference is */
void ob_reference_select(ob_reference_t *r, int16_t kind)
{
    if (r->kind == OB_REF_SINE) {
        r->pf.x = r->r0;
        r->pf.v = r->r1;
        r->pf.a = r->r2;
    }
    r->kind = kind;
    r->offset = 0.0f;
    r->amp = 0.0f;
    r->slope_lpf = r->pf.x;
}

void ob_reference_update(ob_reference_t *r, uint32_t now_us, float beta, float ground_slope, bool tips_ok)
{
    int16_t k = r->kind;
    float x;
    if (!r->primed) {
        ob_reference_reset_to(r, beta, ground_slope);
    }
    if (k == OB_REF_SINE) {
        float t = (float)ob_sdiff_us(now_us, r->t0_us) * 1e-6f;
        float w = r->w;
        float a = r->amp;
        float ph = w * t + r->phase;
        float s = ob_sinf(ph);
        float c = ob_cosf(ph);
        r->r0 = r->offset + a * s;
        r->r1 = a * w * c;
        r->r2 = -a * w * w * s;
        r->r3 = -a * w * w * w * c;
        return;
    }
    if (k == OB_REF_STEP) {
        x = r->offset + r->amp;
    } else if (k == OB_REF_CHIRP) {
        float t = (float)ob_sdiff_us(now_us, r->t0_us) * 1e-6f;
        float tt;
        float ph;
        if (t < 0.0f) {
            t = 0.0f;
        }
        tt = t < r->dur ? t : r->dur;
        ph = OB_TWO_PI_F * (r->f0 * tt + 0.5f * (r->f1 - r->f0) * tt * tt / r->dur); /* dur >= 1e-3 */
        x = r->offset + r->amp * ob_sinf(ph);
    } else if (k == OB_REF_TERRAIN) {
        if (tips_ok) {
            r->slope_lpf += r->lpf_a * (ground_slope - r->slope_lpf);
        }
        x = r->slope_lpf + r->offset;
    } else {
        x = r->offset;
    }
    x = ob_satf(x, r->r_max);
    prefilter3_step(&r->pf, x);
    r->r0 = r->pf.x;
    r->r1 = r->pf.v;
    r->r2 = r->pf.a;
    r->r3 = r->pf.j;
}
