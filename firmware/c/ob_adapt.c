/* adapt.py: online adaptation of the valve gain theta4 and the compliance gain theta5 from the D2 estimate
 * (NRCDC; not in the paper). Normalised gradient step on D2 ~ da4 r4 + da5 r5 with projection |a| <= a_max:
 *   a += gamma h D2 r / (nu^2 + |r|^2),  th4 = th4n (1 + a4),  th5 = th5n (1 + a5);
 * adapt_mode: OB_ADAPT_COMMON one factor a4 = a5 (r = r4 + r5), OB_ADAPT_THETA4 r5 = 0, OB_ADAPT_BOTH (adapt.py). */
#include "ob_adapt.h"
#include "ob_fmath.h"
#include "ob_records.h" /* OB_H_S */

void ob_adapt_configure(ob_adapt_t *a, const ob_params_t *p)
{
    float nu = p->adapt_nu;
    a->gamma = p->adapt_gain;
    a->nu2 = nu * nu;
    a->a_max = p->adapt_max;
    a->mode = ob_choice(p->adapt_mode);
    a->th4n = p->theta4;
    a->th5n = p->theta5 * p->f32_comp;
    ob_adapt_reset(a);
}

void ob_adapt_init(ob_adapt_t *a, const ob_params_t *p)
{
    a->a4 = a->a5 = 0.0f;
    ob_adapt_configure(a, p);
}

void ob_adapt_reset(ob_adapt_t *a)
{
    a->a4 = a->a5 = 0.0f;
    a->th4 = a->th4n;
    a->th5 = a->th5n;
}

void ob_adapt_step(ob_adapt_t *a, float d2, float r4, float r5)
{
    float g = a->gamma;
    float am;
    float a4;
    float a5;
    if (g <= 0.0f) {
        return;
    }
    am = a->a_max;
    if (a->mode == OB_ADAPT_COMMON) {
        float r = r4 + r5;
        a4 = ob_satf(a->a4 + g * OB_H_S * d2 * r / (a->nu2 + r * r), am); /* nu2 >= 1e-6 (adapt_nu range) */
        a5 = a4;
    } else {
        float k;
        if (a->mode == OB_ADAPT_THETA4) {
            r5 = 0.0f; /* a5 stays 0 and the normalisation sees r4 alone */
        }
        k = g * OB_H_S * d2 / (a->nu2 + r4 * r4 + r5 * r5);
        a4 = ob_satf(a->a4 + k * r4, am);
        a5 = ob_satf(a->a5 + k * r5, am);
    }
    a->a4 = a4;
    a->a5 = a5;
    a->th4 = a->th4n * (1.0f + a4);
    a->th5 = a->th5n * (1.0f + a5);
}
