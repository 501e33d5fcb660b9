/* observers.py: the disturbance observers (ob_observers.c) */
#ifndef OB_OBSERVERS_H
#define OB_OBSERVERS_H

#include <stdbool.h>
#include <stdint.h>

#include "ob_params.h"

typedef struct {
    int16_t kind;
    float a1, a2, a3, a4, a5, b1;
    int16_t n_iter;
    float w1, w2, d1_max, d2_max;
    float y2_lim, y3_lim, z2_lim; /* designed ranges of z0, z3, z2 (observers.py configure) */
    float z0, z1, z2, z3, z4, m2, m3, d1, d1dot, d2;
    bool enabled;
    /* the implicit FTDO carries its errors e0 = z0 - y2, e3 = z3 - y3 and the last y2, y3 (z0 = y2 + e0):
     * binary32 z0 ~ y2 would resolve E no finer than ulp(y2), coarser than the set-valued zone h^3 a3 */
    float e0, e3, y2_last, y3_last;
} ob_observers_t;

void ob_observers_init(ob_observers_t *o, const ob_params_t *p, bool enabled);
void ob_observers_configure(ob_observers_t *o, const ob_params_t *p);
void ob_observers_reset(ob_observers_t *o, float y2, float y3);
void ob_observers_prime(ob_observers_t *o, float y2, float y3, float m2, float m3);
void ob_observers_reprime(ob_observers_t *o, float y2, float y3);
void ob_observers_correct(ob_observers_t *o, float y2, float y3);
void ob_observers_store(ob_observers_t *o, float m2, float m3);

#endif
