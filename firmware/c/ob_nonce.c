/* nonce.py: the operator nonce, freshness of the cab terminal's ARM and RESET (issue 23 item 5).
 *
 * xorshift32 from a 32-bit seed; 16-bit nonces, never 0 and never the previous one; renewed WINDOW_US after
 * publication (the previous one accepted for GRACE_US more) and after every ARM/RESET, accepted or refused.
 * Operation for operation as firmware/nonce.py (uint32, modular times).
 */
#include "ob_nonce.h"
#include "ob_fmath.h"

#define OB_NONCE_SEED_MIX 0x9E3779B9u
#define OB_NONCE_ZERO_SEED 0x6D2B79F5u

static uint32_t xorshift32(uint32_t x)
{
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    return x;
}

static void draw(ob_nonce_t *n)
{
    uint32_t last = n->current;
    uint32_t v = 0u;
    int16_t i;
    for (i = 0; i < 8; i++) { /* a 0 or a repeat costs another step */
        n->state = xorshift32(n->state);
        v = ((n->state >> 16) ^ n->state) & 0xFFFFu;
        if (v != 0u && v != last) {
            break;
        }
    }
    n->current = v;
    n->drawn += 1u;
}

void ob_nonce_seed(ob_nonce_t *n, uint32_t seed)
{
    int16_t i;
    uint32_t x = seed ^ OB_NONCE_SEED_MIX;
    n->state = x != 0u ? x : OB_NONCE_ZERO_SEED;
    for (i = 0; i < 4; i++) { /* decorrelate nearby seeds */
        n->state = xorshift32(n->state);
    }
    n->current = 0u;
    n->prev = 0u;
    n->prev_until_us = 0u;
    n->issued_us = 0u;
    n->started = false;
    n->refusals = 0u;
    n->accepted = 0u;
    n->drawn = 0u;
    draw(n);
}

void ob_nonce_tick(ob_nonce_t *n, uint32_t now_us)
{
    if (!n->started) {
        n->started = true;
        n->issued_us = now_us;
        return;
    }
    if (now_us - n->issued_us >= OB_NONCE_WINDOW_US) {
        n->prev = n->current;
        n->prev_until_us = now_us + OB_NONCE_GRACE_US;
        draw(n);
        n->issued_us = now_us;
    }
    if (n->prev != 0u && now_us - n->prev_until_us < 0x80000000u) {
        n->prev = 0u; /* its grace has passed */
    }
}

bool ob_nonce_use(ob_nonce_t *n, uint32_t nonce, uint32_t now_us)
{
    uint32_t v = nonce & 0xFFFFu;
    bool ok = v != 0u && (v == n->current || (v == n->prev && now_us - n->prev_until_us >= 0x80000000u));
    if (ok) {
        n->accepted += 1u;
    } else {
        n->refusals += 1u;
    }
    n->prev = 0u;
    draw(n);
    n->issued_us = now_us;
    return ok;
}
