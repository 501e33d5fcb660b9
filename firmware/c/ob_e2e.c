/* AUTOSAR E2E Profile 11 nibble mode and E2E_SMCheck (see ob_e2e.h; the Python twin is hal/e2e.py). */
#include <stddef.h>

#include "ob_e2e.h"

/* CRC-8 poly 0x1D, entry i = the CRC of octet i from 0 (hal.e2e.CRC8_TABLE) */
static const uint16_t OB_E2E_CRC8_TABLE[256] = {
    0x00u, 0x1Du, 0x3Au, 0x27u, 0x74u, 0x69u, 0x4Eu, 0x53u, 0xE8u, 0xF5u, 0xD2u, 0xCFu, 0x9Cu, 0x81u, 0xA6u, 0xBBu,
    0xCDu, 0xD0u, 0xF7u, 0xEAu, 0xB9u, 0xA4u, 0x83u, 0x9Eu, 0x25u, 0x38u, 0x1Fu, 0x02u, 0x51u, 0x4Cu, 0x6Bu, 0x76u,
    0x87u, 0x9Au, 0xBDu, 0xA0u, 0xF3u, 0xEEu, 0xC9u, 0xD4u, 0x6Fu, 0x72u, 0x55u, 0x48u, 0x1Bu, 0x06u, 0x21u, 0x3Cu,
    0x4Au, 0x57u, 0x70u, 0x6Du, 0x3Eu, 0x23u, 0x04u, 0x19u, 0xA2u, 0xBFu, 0x98u, 0x85u, 0xD6u, 0xCBu, 0xECu, 0xF1u,
    0x13u, 0x0Eu, 0x29u, 0x34u, 0x67u, 0x7Au, 0x5Du, 0x40u, 0xFBu, 0xE6u, 0xC1u, 0xDCu, 0x8Fu, 0x92u, 0xB5u, 0xA8u,
    0xDEu, 0xC3u, 0xE4u, 0xF9u, 0xAAu, 0xB7u, 0x90u, 0x8Du, 0x36u, 0x2Bu, 0x0Cu, 0x11u, 0x42u, 0x5Fu, 0x78u, 0x65u,
    0x94u, 0x89u, 0xAEu, 0xB3u, 0xE0u, 0xFDu, 0xDAu, 0xC7u, 0x7Cu, 0x61u, 0x46u, 0x5Bu, 0x08u, 0x15u, 0x32u, 0x2Fu,
    0x59u, 0x44u, 0x63u, 0x7Eu, 0x2Du, 0x30u, 0x17u, 0x0Au, 0xB1u, 0xACu, 0x8Bu, 0x96u, 0xC5u, 0xD8u, 0xFFu, 0xE2u,
    0x26u, 0x3Bu, 0x1Cu, 0x01u, 0x52u, 0x4Fu, 0x68u, 0x75u, 0xCEu, 0xD3u, 0xF4u, 0xE9u, 0xBAu, 0xA7u, 0x80u, 0x9Du,
    0xEBu, 0xF6u, 0xD1u, 0xCCu, 0x9Fu, 0x82u, 0xA5u, 0xB8u, 0x03u, 0x1Eu, 0x39u, 0x24u, 0x77u, 0x6Au, 0x4Du, 0x50u,
    0xA1u, 0xBCu, 0x9Bu, 0x86u, 0xD5u, 0xC8u, 0xEFu, 0xF2u, 0x49u, 0x54u, 0x73u, 0x6Eu, 0x3Du, 0x20u, 0x07u, 0x1Au,
    0x6Cu, 0x71u, 0x56u, 0x4Bu, 0x18u, 0x05u, 0x22u, 0x3Fu, 0x84u, 0x99u, 0xBEu, 0xA3u, 0xF0u, 0xEDu, 0xCAu, 0xD7u,
    0x35u, 0x28u, 0x0Fu, 0x12u, 0x41u, 0x5Cu, 0x7Bu, 0x66u, 0xDDu, 0xC0u, 0xE7u, 0xFAu, 0xA9u, 0xB4u, 0x93u, 0x8Eu,
    0xF8u, 0xE5u, 0xC2u, 0xDFu, 0x8Cu, 0x91u, 0xB6u, 0xABu, 0x10u, 0x0Du, 0x2Au, 0x37u, 0x64u, 0x79u, 0x5Eu, 0x43u,
    0xB2u, 0xAFu, 0x88u, 0x95u, 0xC6u, 0xDBu, 0xFCu, 0xE1u, 0x5Au, 0x47u, 0x60u, 0x7Du, 0x2Eu, 0x33u, 0x14u, 0x09u,
    0x7Fu, 0x62u, 0x45u, 0x58u, 0x0Bu, 0x16u, 0x31u, 0x2Cu, 0x97u, 0x8Au, 0xADu, 0xB0u, 0xE3u, 0xFEu, 0xD9u, 0xC4u,
};

uint16_t ob_e2e_crc8(uint16_t crc, const uint16_t *octets, uint16_t n)
{
    uint16_t i;
    crc &= 0xFFu;
    for (i = 0u; i < n; i++) {
        crc = OB_E2E_CRC8_TABLE[(crc ^ octets[i]) & 0xFFu];
    }
    return crc;
}

uint16_t ob_e2e_p11_crc(uint16_t data_id, const uint16_t *octets, uint16_t dlc)
{
    uint16_t c = OB_E2E_CRC8_TABLE[data_id & 0xFFu]; /* DataID low octet from init 0 */
    c = OB_E2E_CRC8_TABLE[c];                        /* then 0x00: the high part travels as the nibble */
    if (dlc > 1u) {
        c = ob_e2e_crc8(c, octets + 1, (uint16_t)(dlc - 1u));
    }
    return c;
}

void ob_e2e_protect(uint16_t *octets, uint16_t dlc, uint16_t data_id, uint16_t counter)
{
    octets[1] = (uint16_t)((((data_id >> 8) & 0x0Fu) << 4) | (counter & 0x0Fu));
    octets[0] = ob_e2e_p11_crc(data_id, octets, dlc);
}

void ob_e2e_sender_init(ob_e2e_sender_t *s, uint16_t data_id)
{
    s->data_id = data_id;
    s->counter = 0u;
}

void ob_e2e_sender_protect(ob_e2e_sender_t *s, uint16_t *octets, uint16_t dlc)
{
    ob_e2e_protect(octets, dlc, s->data_id, s->counter);
    s->counter = s->counter >= OB_E2E_COUNTER_MAX ? 0u : (uint16_t)(s->counter + 1u);
}

void ob_e2e_config_default(ob_e2e_config_t *cfg)
{
    cfg->max_delta_counter = 2u;
    cfg->window_size = 4u;
    cfg->min_ok_init = 2u;
    cfg->max_error_init = 1u;
    cfg->min_ok_valid = 1u;
    cfg->max_error_valid = 2u;
    cfg->min_ok_invalid = 3u;
    cfg->max_error_invalid = 0u;
}

static int ob_e2e_config_ok(const ob_e2e_config_t *c)
{
    uint16_t w = c->window_size;
    return w >= 1u && w <= OB_E2E_WINDOW_MAX && c->max_delta_counter >= 1u
           && c->max_delta_counter <= OB_E2E_COUNTER_MAX && c->min_ok_init >= 1u && c->min_ok_init <= w
           && c->min_ok_valid >= 1u && c->min_ok_valid <= w && c->min_ok_invalid >= 1u && c->min_ok_invalid <= w
           && c->max_error_init <= w && c->max_error_valid <= w && c->max_error_invalid <= w;
}

void ob_e2e_rx_reset(ob_e2e_rx_t *r)
{
    uint16_t i;
    r->synced = 0u;
    r->last_counter = 0u;
    r->status = OB_E2E_NONEWDATA;
    r->sm_state = OB_E2E_SM_NODATA;
    r->use = 0u;
    for (i = 0u; i < OB_E2E_WINDOW_MAX; i++) {
        r->window[i] = OB_E2E_NONEWDATA; /* AUTOSAR: E2E_P_NOTAVAILABLE, neither OK nor ERROR */
    }
    r->window_top = 0u;
    r->ok_count = 0u;
    r->error_count = 0u;
}

int ob_e2e_rx_init(ob_e2e_rx_t *r, uint16_t data_id, const ob_e2e_config_t *cfg)
{
    int rc = 0;
    r->data_id = data_id;
    if (cfg != NULL && ob_e2e_config_ok(cfg)) {
        r->cfg = *cfg;
    } else {
        ob_e2e_config_default(&r->cfg);
        rc = cfg == NULL ? 0 : -1;
    }
    r->n.frames = 0u;
    r->n.ok = 0u;
    r->n.lost = 0u;
    r->n.repeated = 0u;
    r->n.jumps = 0u;
    r->n.errors = 0u;
    r->n.nodata = 0u;
    r->n.discarded = 0u;
    r->n.invalid_entries = 0u;
    ob_e2e_rx_reset(r);
    return rc;
}

int ob_e2e_rx_init_msg(ob_e2e_rx_t *r, const ob_dbc_message_t *msg)
{
    ob_e2e_config_t c;
    c.max_delta_counter = msg->e2e_max_delta_counter;
    c.window_size = msg->e2e_window_size;
    c.min_ok_init = msg->e2e_min_ok_state_init;
    c.max_error_init = msg->e2e_max_error_state_init;
    c.min_ok_valid = msg->e2e_min_ok_state_valid;
    c.max_error_valid = msg->e2e_max_error_state_valid;
    c.min_ok_invalid = msg->e2e_min_ok_state_invalid;
    c.max_error_invalid = msg->e2e_max_error_state_invalid;
    return ob_e2e_rx_init(r, msg->e2e_data_id, &c);
}

uint16_t ob_e2e_check(ob_e2e_rx_t *r, const uint16_t *octets, uint16_t dlc)
{
    uint16_t b1;
    uint16_t ctr;
    uint16_t st;
    if (dlc < 2u) {
        r->status = OB_E2E_ERROR;
        return OB_E2E_ERROR;
    }
    b1 = (uint16_t)(octets[1] & 0xFFu);
    ctr = (uint16_t)(b1 & 0x0Fu);
    if ((b1 >> 4) != ((r->data_id >> 8) & 0x0Fu) || ctr > OB_E2E_COUNTER_MAX
        || (octets[0] & 0xFFu) != ob_e2e_p11_crc(r->data_id, octets, dlc)) {
        r->status = OB_E2E_ERROR;
        return OB_E2E_ERROR;
    }
    if (r->synced == 0u) {
        st = OB_E2E_OK; /* the first valid frame synchronises the receiver */
        r->synced = 1u;
    } else {
        uint16_t delta = ctr >= r->last_counter ? (uint16_t)(ctr - r->last_counter)
                                                : (uint16_t)(ctr + OB_E2E_COUNTER_MAX + 1u - r->last_counter);
        if (delta == 0u) {
            st = OB_E2E_REPEATED;
        } else if (delta == 1u) {
            st = OB_E2E_OK;
        } else if (delta <= r->cfg.max_delta_counter) {
            st = OB_E2E_OKSOMELOST;
            r->n.lost += (uint32_t)(delta - 1u);
        } else {
            st = OB_E2E_WRONGSEQUENCE;
        }
    }
    r->last_counter = ctr;
    r->status = st;
    return st;
}

static void ob_e2e_sm_add(ob_e2e_rx_t *r, uint16_t mapped)
{
    uint16_t i;
    uint16_t ok = 0u;
    uint16_t err = 0u;
    uint16_t w = r->cfg.window_size;
    r->window[r->window_top] = mapped;
    r->window_top = (uint16_t)(r->window_top + 1u >= w ? 0u : r->window_top + 1u);
    for (i = 0u; i < w; i++) {
        if (r->window[i] == OB_E2E_OK) {
            ok = (uint16_t)(ok + 1u);
        } else if (r->window[i] == OB_E2E_ERROR) {
            err = (uint16_t)(err + 1u);
        }
    }
    r->ok_count = ok;
    r->error_count = err;
}

uint16_t ob_e2e_sm_check(ob_e2e_rx_t *r, uint16_t profile_status)
{
    const ob_e2e_config_t *c = &r->cfg;
    uint16_t st = profile_status == OB_E2E_OKSOMELOST ? OB_E2E_OK : profile_status;
    uint16_t before = r->sm_state;
    switch (r->sm_state) {
    case OB_E2E_SM_NODATA:
        if (st != OB_E2E_ERROR && st != OB_E2E_NONEWDATA) {
            ob_e2e_sm_add(r, st);
            r->sm_state = OB_E2E_SM_INIT;
        }
        break;
    case OB_E2E_SM_INIT:
        ob_e2e_sm_add(r, st);
        if (r->error_count <= c->max_error_init && r->ok_count >= c->min_ok_init) {
            r->sm_state = OB_E2E_SM_VALID;
        } else if (r->error_count > c->max_error_init) {
            r->sm_state = OB_E2E_SM_INVALID;
        }
        break;
    case OB_E2E_SM_VALID:
        ob_e2e_sm_add(r, st);
        if (!(r->error_count <= c->max_error_valid && r->ok_count >= c->min_ok_valid)) {
            r->sm_state = OB_E2E_SM_INVALID;
        }
        break;
    default: /* INVALID */
        ob_e2e_sm_add(r, st);
        if (r->error_count <= c->max_error_invalid && r->ok_count >= c->min_ok_invalid) {
            r->sm_state = OB_E2E_SM_VALID;
        }
        break;
    }
    if (r->sm_state == OB_E2E_SM_INVALID && before != OB_E2E_SM_INVALID) {
        r->n.invalid_entries += 1u;
    }
    return r->sm_state;
}

int ob_e2e_rx_frame(ob_e2e_rx_t *r, const uint16_t *octets, uint16_t dlc)
{
    uint16_t st = ob_e2e_check(r, octets, dlc);
    uint16_t sm = ob_e2e_sm_check(r, st);
    int good = st == OB_E2E_OK || st == OB_E2E_OKSOMELOST;
    r->n.frames += 1u;
    r->use = (uint16_t)(good && sm == OB_E2E_SM_VALID);
    if (r->use != 0u) {
        r->n.ok += 1u;
    } else if (good) {
        r->n.discarded += 1u;
    } else if (st == OB_E2E_REPEATED) {
        r->n.repeated += 1u;
    } else if (st == OB_E2E_WRONGSEQUENCE) {
        r->n.jumps += 1u;
    } else {
        r->n.errors += 1u;
    }
    return (int)r->use;
}

uint16_t ob_e2e_rx_nodata(ob_e2e_rx_t *r)
{
    r->n.nodata += 1u;
    r->use = 0u;
    r->status = OB_E2E_NONEWDATA;
    return ob_e2e_sm_check(r, OB_E2E_NONEWDATA);
}
