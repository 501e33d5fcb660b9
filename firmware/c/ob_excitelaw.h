/* excitelaw.py: the bench's excitation law (ob_excitelaw.c), on the law
 * that holds it (ob_laws.h's struct ob_law) */
#ifndef OB_EXCITELAW_H
#define OB_EXCITELAW_H

#include <stdbool.h>
#include <stdint.h>

#include "ob_estimation.h"

/* excite kinds (firmware/excitelaw.py) */
#define OB_EXC_PRBS 0
#define OB_EXC_CHIRP 1
#define OB_EXC_RAMP 2

typedef struct {
    int16_t kind;
    float kp, amp, u_lim, hold, s0, s1, s2, s3;
    int32_t n_steps, settle, run, bit_ticks, taper;
    uint16_t lfsr, seed_state;
    float bit, f, f_mul, phase;
    float f_lo, phase_lo, g; /* chirp: f and phase as compensated sums, f grows by g = f_mul - 1 */
    int32_t k;
    bool done;
    float u_exc, f0;
} ob_excite_t;

struct ob_law;

/* 0 ok, 1 kind, 2 steps count; times in s are rounded to ticks here */
int16_t ob_excite_set_plan(struct ob_law *l, int16_t kind, float kp_v_rad, float amplitude_v, float u_limit_v,
                           float hold_rad, const float steps_rad[4], int16_t n_steps, float settle_s,
                           float duration_s, float bit_s, int32_t seed, float f0_hz, float f1_hz, float taper_s);
void ob_excite_reset(struct ob_law *l);

float ob_excite_update(struct ob_law *l, const ob_estimator_t *est);

#endif
