/* nonce.py: the operator nonce, freshness of ARM/RESET (ob_nonce.c) */
#ifndef OB_NONCE_H
#define OB_NONCE_H

#include <stdbool.h>
#include <stdint.h>

#define OB_NONCE_WINDOW_US 2000000u /* nonce.WINDOW_US */
#define OB_NONCE_GRACE_US 300000u   /* nonce.GRACE_US */
typedef struct {
    uint32_t state, current, issued_us, prev, prev_until_us, refusals, accepted, drawn;
    bool started;
} ob_nonce_t;

void ob_nonce_seed(ob_nonce_t *n, uint32_t seed);
void ob_nonce_tick(ob_nonce_t *n, uint32_t now_us);
bool ob_nonce_use(ob_nonce_t *n, uint32_t nonce, uint32_t now_us);

#endif
