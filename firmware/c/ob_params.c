/* params.py: the parameter table's defaults, choice codes and validation (ob_params.h) */
#include <stddef.h>

#include "ob_fmath.h"
#include "ob_linkage.h"
#include "ob_params.h"

const ob_param_spec_t OB_PARAM_SPECS[OB_N_PARAMS] = OB_PARAM_SPECS_INIT;

void ob_params_defaults(ob_params_t *p)
{
    float *v = (float *)(void *)p; /* ob_params_t is OB_N_PARAMS floats, in table order */
    int16_t i;
    for (i = 0; i < OB_N_PARAMS; i++) {
        v[i] = OB_PARAM_SPECS[i].def;
    }
}

int16_t ob_choice(float v)
{
    return (int16_t)v; /* validated whole and in range (|v| <= 100), so exact */
}

#define OB_PARAM_INDEX(f) ((int16_t)(offsetof(ob_params_t, f) / sizeof(float)))
#define OB_LINKAGE_SIN_MIN 0.05f /* params.py LINKAGE_SIN_MIN */

/* params.check_linkage: stroke_at_l20_m within 0 .. stroke_max_m, and the cylinder length at both stroke
 * ends closes the triangle P-Q-R with sin(angle) >= OB_LINKAGE_SIN_MIN (so l2 > 0 and g1 > 0 for every
 * clamped stroke); the index of the offending parameter, -1 if the geometry holds */
static int16_t check_linkage(const ob_params_t *p)
{
    ob_linkage_t lk;
    int16_t i;
    float s20 = p->stroke_at_l20_m;
    float smax = p->stroke_max_m;
    if (!(s20 >= 0.0f && s20 <= smax)) {
        return OB_PARAM_INDEX(stroke_at_l20_m);
    }
    ob_linkage_init(&lk, p->l_pq_m, p->l_pr_m, p->l20_m, s20);
    for (i = 0; i < 2; i++) {
        float l2 = ob_linkage_l2_m(&lk, i == 0 ? 0.0f : smax);
        float c = ob_linkage_cos_angle(&lk, l2);
        if (!(l2 > 0.0f && c > -1.0f && c < 1.0f && ob_sqrtf(1.0f - c * c) >= OB_LINKAGE_SIN_MIN)) {
            return OB_PARAM_INDEX(l20_m);
        }
    }
    return -1;
}

int16_t ob_params_validate(const ob_params_t *p)
{
    const float *v = (const float *)(const void *)p;
    int16_t i;
    for (i = 0; i < OB_N_PARAMS; i++) {
        float x = v[i];
        if (!ob_isfinite(x) || !(x >= OB_PARAM_SPECS[i].lo && x <= OB_PARAM_SPECS[i].hi)) {
            return i;
        }
        if (OB_PARAM_SPECS[i].integer && x != (float)ob_choice(x)) {
            return i; /* a choice code or count must be whole */
        }
        /* a safety parameter beyond its hard limit (params.py SAFETY_LIMITS): a file may only tighten it */
        if ((OB_PARAM_SPECS[i].tighter < 0 && x > OB_PARAM_SPECS[i].limit)
            || (OB_PARAM_SPECS[i].tighter > 0 && x < OB_PARAM_SPECS[i].limit)) {
            return i;
        }
    }
    return check_linkage(p);
}
