/* reference.py: the reference trajectory (ob_reference.c) */
#ifndef OB_REFERENCE_H
#define OB_REFERENCE_H

#include <stdbool.h>
#include <stdint.h>

#include "ob_params.h"

/* reference kinds (firmware/reference.py) */
#define OB_REF_HOLD 0
#define OB_REF_SINE 1
#define OB_REF_STEP 2
#define OB_REF_CHIRP 3
#define OB_REF_TERRAIN 4

typedef struct {
    float w, c0, c1, c2, x, v, a, j;
} ob_prefilter3_t;

typedef struct {
    int16_t kind;
    float amp, w, phase;
    uint32_t t0_us;
    float offset, f0, f1, dur;
    ob_prefilter3_t pf;
    float lpf_a, slope_lpf, r_max, r0, r1, r2, r3;
    bool primed;
} ob_reference_t;

void ob_reference_init(ob_reference_t *r, const ob_params_t *p);
void ob_reference_configure(ob_reference_t *r, const ob_params_t *p);
/* 0 ok, 1 unknown kind, 2 non-finite amplitude/frequency/offset, 3 |amplitude| + |offset| > ref_max_rad */
int16_t ob_reference_set(ob_reference_t *r, int16_t kind, float amplitude_rad, float freq_rad_s, float phase_rad,
                         uint32_t t0_us, float offset_rad, float f0_hz, float f1_hz, float duration_s);
void ob_reference_reset_to(ob_reference_t *r, float beta, float ground_slope);
void ob_reference_select(ob_reference_t *r, int16_t kind); /* OB_REF_TERRAIN or OB_REF_HOLD, bumpless */
void ob_reference_update(ob_reference_t *r, uint32_t now_us, float beta, float ground_slope, bool tips_ok);

#endif
