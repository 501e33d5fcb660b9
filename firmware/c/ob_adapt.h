/* adapt.py: online theta4/theta5 adaptation (ob_adapt.c) */
#ifndef OB_ADAPT_H
#define OB_ADAPT_H

#include <stdbool.h>
#include <stdint.h>

#include "ob_params.h"

typedef struct {
    float gamma, nu2, a_max, a4, a5, th4n, th5n, th4, th5;
    int16_t mode; /* adapt_mode: OB_ADAPT_COMMON, OB_ADAPT_THETA4, OB_ADAPT_BOTH */
} ob_adapt_t;

void ob_adapt_init(ob_adapt_t *a, const ob_params_t *p);
void ob_adapt_configure(ob_adapt_t *a, const ob_params_t *p);
void ob_adapt_reset(ob_adapt_t *a);
void ob_adapt_step(ob_adapt_t *a, float d2, float r4, float r5);

#endif
