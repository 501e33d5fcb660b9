/* linkage.py: the P-Q-R linkage, the one home of the cylinder kinematics (eq. 1, 2, 5). */
#include "ob_linkage.h"
#include "ob_fmath.h"

void ob_linkage_init(ob_linkage_t *k, float l_pq_m, float l_pr_m, float l20_m, float stroke_at_l20_m)
{
    k->l_pq_m = l_pq_m;
    k->l_pr_m = l_pr_m;
    k->l20_m = l20_m;
    k->stroke_at_l20_m = stroke_at_l20_m;
    k->a_pp_m2 = l_pq_m * l_pq_m + l_pr_m * l_pr_m;
    k->two_a_m2 = 2.0f * l_pq_m * l_pr_m; /* >= 2 * 0.05^2 by the parameter ranges */
    k->lqlr_m2 = 0.5f * k->two_a_m2;
    k->cos_zeta0 = ob_linkage_cos_angle(k, l20_m);
    k->zeta0_rad = ob_acosf(ob_satf(k->cos_zeta0, 1.0f));
    k->sin_zeta0 = ob_sqrtf(1.0f - ob_satf(k->cos_zeta0, 1.0f) * ob_satf(k->cos_zeta0, 1.0f));
}

float ob_linkage_l2_m(const ob_linkage_t *k, float stroke_m)
{
    return k->l20_m + (stroke_m - k->stroke_at_l20_m);
}

float ob_linkage_cos_angle(const ob_linkage_t *k, float l2_m)
{
    return (k->a_pp_m2 - l2_m * l2_m) / k->two_a_m2; /* eq. 1, corrected (#1), not clamped */
}

/* zeta from x_L = l2 - l20 (eq. 1), with cos and sin of zeta + zeta0 for eq. 5. Python evaluates
 * acos(cos_angle(l2)) - zeta0; in binary32 that difference of two ~0.8 rad angles loses 2.7e-7 rad
 * (x 2500 V/rad in NRCDC: 7e-4 V). The same relation without the cancellation: dc = c - c0 =
 * -x_L (l2 + l20) / (2 lPQ lPR), sin zeta = -dc (c0 (c0 + c) / (s + s0) + s0), cos zeta = c c0 + s s0. */
float ob_linkage_zeta_rad(const ob_linkage_t *k, float x_l_m, float *cos_angle, float *sin_angle)
{
    float l2 = k->l20_m + x_l_m;
    float c0 = k->cos_zeta0;
    float s0 = k->sin_zeta0;
    float dc = -x_l_m * (l2 + k->l20_m) / k->two_a_m2;
    float c = c0 + dc;
    float s;
    float ss;
    float sz;
    float cz;
    if (c < -1.0f || c > 1.0f) { /* beyond the linkage's reach (garbage stroke): clamp like Python */
        c = ob_satf(c, 1.0f);
        dc = c - c0;
    }
    s = ob_sqrtf(1.0f - c * c);
    ss = s + s0;
    ss = ss > 1e-6f ? ss : 1e-6f;
    sz = -dc * (c0 * (c0 + c) / ss + s0);
    cz = c * c0 + s * s0;
    *cos_angle = c;
    *sin_angle = s;
    if (cz > 0.0f) {
        return ob_atanf(sz / cz);
    }
    if (cz < 0.0f) {
        return ob_atanf(sz / cz) + (sz >= 0.0f ? OB_PI_F : -OB_PI_F);
    }
    return sz >= 0.0f ? OB_HALF_PI_F : -OB_HALF_PI_F;
}

float ob_linkage_g1_m_rad(const ob_linkage_t *k, float sin_angle, float l2_m)
{
    return k->lqlr_m2 * sin_angle / l2_m; /* eq. 5: g1 = dl2/dzeta */
}

float ob_linkage_dg1_m(const ob_linkage_t *k, float cos_angle, float g1_m_rad, float l2_m)
{
    return (k->lqlr_m2 * cos_angle - g1_m_rad * g1_m_rad) / l2_m; /* model_notes #6 */
}
