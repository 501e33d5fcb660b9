/* linkage.py: the cylinder-to-joint geometry (ob_linkage.c) */
#ifndef OB_LINKAGE_H
#define OB_LINKAGE_H

#include <stdbool.h>
#include <stdint.h>

typedef struct {
    float l_pq_m, l_pr_m, l20_m, stroke_at_l20_m, a_pp_m2, two_a_m2, lqlr_m2, cos_zeta0, sin_zeta0, zeta0_rad;
} ob_linkage_t;

void ob_linkage_init(ob_linkage_t *k, float l_pq_m, float l_pr_m, float l20_m, float stroke_at_l20_m);
float ob_linkage_l2_m(const ob_linkage_t *k, float stroke_m);
float ob_linkage_cos_angle(const ob_linkage_t *k, float l2_m);
float ob_linkage_zeta_rad(const ob_linkage_t *k, float x_l_m, float *cos_angle, float *sin_angle);
float ob_linkage_g1_m_rad(const ob_linkage_t *k, float sin_angle, float l2_m);
float ob_linkage_dg1_m(const ob_linkage_t *k, float cos_angle, float g1_m_rad, float l2_m);

#endif
