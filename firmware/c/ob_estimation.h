/* estimation.py: the state estimator (ob_estimation.c) */
#ifndef OB_ESTIMATION_H
#define OB_ESTIMATION_H

#include <stdbool.h>
#include <stdint.h>

#include "ob_linkage.h"
#include "ob_params.h"
#include "ob_records.h"

#define OB_G1_MIN_M 1e-3f    /* floor of g1 (estimation.py G1_MIN_M) */

/* SVF2 state kept as the tracking error e = u - y (small) and yd, not y itself: the same filter, but
 * float32 keeps the derivative's precision where y + h yd on a large y would round the increment away */
typedef struct {
    float w2h, den, h, e, yd, u_last;
} ob_svf2_t;

/* estimation.py EchoWindow: the last n readings of one ultrasonic, their nearest and farthest */
#define OB_ECHO_MAX 16
typedef struct {
    float buf[OB_ECHO_MAX];
    int16_t n, k, fill, nk;
    uint32_t count;
    bool primed; /* a reading seen (Python's count = -1 before the first) */
    float near, far, a, top;
    bool top_primed;
} ob_echo_t;

/* estimation.py Limits: designed ranges of the inputs and states (docs/ranges.md), from the parameters */
typedef struct {
    float th, rate, zd, bd, p, x3, tip, bias; /* the saturations */
    float g1, rv, f31, c32, f33, m3;          /* what follows from them */
} ob_limits_t;

typedef struct {
    /* parameters (derived once in configure) */
    ob_linkage_t lk;
    ob_limits_t lim; /* every input saturated to it at entry */
    float smax; /* stroke_max_m: the stroke is clamped to 0 .. smax */
    float a1, a2, v01, v02, ps, pr, inv_ip, tip_off_l, tip_off_r, imu_off, gyro_off, p_off_a, p_off_b, inv_span;
    float bias_a; /* gyro-bias tracker step h / gyro_bias_tau_s (0: off) */
    ob_svf2_t svf_l2, svf_roll, svf_gyro;
    /* outputs */
    float l2, x_l, zeta, zeta_dot, g1, dg1, vartheta, vartheta_dot, vartheta_ddot, beta, beta_dot, p1, p2, x3,
        f31_pos, f31_neg, c32, f33, tip_l, tip_r, ground_angle, ground_slope, roll_rate_diff;
    bool primed;
    float gyro_bias;
    /* crop mode (canopy_mode 1): the tips' echo windows, the clearance the tip check uses */
    ob_echo_t echo_l, echo_r;
    float clear_l, clear_r, half_span;
    bool crop;
} ob_estimator_t;

void ob_svf2_init(ob_svf2_t *s, float w);
void ob_svf2_reset(ob_svf2_t *s, float y);
void ob_svf2_step(ob_svf2_t *s, float u);
float ob_svf2_y(const ob_svf2_t *s);
void ob_limits_init(ob_limits_t *l, const ob_params_t *p);
void ob_estimator_init(ob_estimator_t *e, const ob_params_t *p);
void ob_estimator_configure(ob_estimator_t *e, const ob_params_t *p);
void ob_estimator_kinematics(ob_estimator_t *e, float stroke);
void ob_estimator_update(ob_estimator_t *e, const ob_inputs_t *inp);

#endif
