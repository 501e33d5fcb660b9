/* laws.py: the control laws (ob_laws.c) */
#ifndef OB_LAWS_H
#define OB_LAWS_H

#include <stdbool.h>
#include <stdint.h>

#include "ob_estimation.h"
#include "ob_excitelaw.h"
#include "ob_observers.h"
#include "ob_params.h"
#include "ob_reference.h"

typedef struct ob_law {
    int16_t name; /* OB_LAW_* */
    bool uses_observers, uses_pressures, with_obs;
    float m2, u_max, th1, th2, th3, th4, th5, th6, c_sf, k1, k2, k3;
    bool zeta_f32;
    /* VFPI; integ, e, u_unsat, integ_max also hold FLC-i/RFC-i's integral of z1 (integral, wi) */
    float kp, ki, kf;
    bool pend_ff;
    float integ, e, u_unsat, integ_max;
    bool integral;
    float wi;
    /* excite (bench) */
    ob_excite_t ex;
} ob_law_t;

void ob_law_init(ob_law_t *l, int16_t name, const ob_params_t *p);
void ob_law_configure(ob_law_t *l, const ob_params_t *p);
void ob_law_reset(ob_law_t *l);
float ob_law_update(ob_law_t *l, const ob_estimator_t *est, const ob_reference_t *ref, const ob_observers_t *obs);
void ob_law_post(ob_law_t *l, float u_applied, bool saturated);
float ob_m2_model(const ob_estimator_t *est, float th1, float th2, float th3, float s);
float ob_m3_model(const ob_estimator_t *est, float th4, float th5, float th6, float u, bool zeta_f32);
float ob_sf(float x2, float c);
float ob_dsf(float x2, float c);
float ob_gain_check(float k1, float k2, float k3, float theta_a, float theta3, float sf_dmin, float g1_max);
float ob_gain_check_impl(float k1, float k2, float k3, float theta2, float theta3, float sf_dmin, float sf_dmax,
                         float g1);

#endif
