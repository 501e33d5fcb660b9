/* calimage.py's reader and the two-slot NV store (the format is in ob_calimage.h).
 *
 * The image is read in small chunks straight from the platform's NV (or from memory), so the reader needs
 * no buffer of the image's size: 64 octets of stack. The checks run in firmware/calimage.py's order, so
 * both give the same reason for the same octets.
 */
#include "ob_calimage.h"

#include "ob_fmath.h"
#include "ob_params.h" /* ob_params_validate, OB_PARAM_SPECS */

#define CHUNK 16u

static const uint16_t IMAGE_MAGIC[4] = {0x4Fu, 0x42u, 0x43u, 0x49u}; /* "OBCI" */
static const uint16_t SLOT_MAGIC[4] = {0x4Fu, 0x42u, 0x43u, 0x53u};  /* "OBCS" */

uint32_t ob_crc32_update(uint32_t crc, const uint16_t *octets, uint32_t n)
{
    uint32_t c = crc ^ 0xFFFFFFFFUL;
    uint32_t i;
    for (i = 0; i < n; i++) {
        int16_t k;
        c ^= (uint32_t)(octets[i] & 0xFFu);
        for (k = 0; k < 8; k++) {
            c = (c & 1UL) != 0UL ? (c >> 1) ^ 0xEDB88320UL : c >> 1;
        }
    }
    return c ^ 0xFFFFFFFFUL;
}

uint32_t ob_calimage_table_hash(void)
{
    uint32_t c = 0;
    int16_t i;
    for (i = 0; i < OB_N_PARAMS; i++) {
        const char *s = OB_PARAM_SPECS[i].name;
        uint16_t o[1];
        if (i > 0) {
            o[0] = 0x2Cu; /* "," */
            c = ob_crc32_update(c, o, 1u);
        }
        while (*s != '\0') {
            o[0] = (uint16_t)((uint16_t)*s & 0xFFu);
            c = ob_crc32_update(c, o, 1u);
            s++;
        }
    }
    return c;
}

static uint32_t get_u16(const uint16_t *b)
{
    return (uint32_t)(b[0] & 0xFFu) | ((uint32_t)(b[1] & 0xFFu) << 8);
}

static uint32_t get_u32(const uint16_t *b)
{
    return get_u16(b) | (get_u16(b + 2) << 16);
}

static void put_u16(uint16_t *b, uint32_t v)
{
    b[0] = (uint16_t)(v & 0xFFu);
    b[1] = (uint16_t)((v >> 8) & 0xFFu);
}

static void put_u32(uint16_t *b, uint32_t v)
{
    put_u16(b, v & 0xFFFFUL);
    put_u16(b + 2, v >> 16);
}

typedef union {
    uint32_t u;
    float f;
} f32_bits_t;

static bool erased(const uint16_t *b, uint32_t n)
{
    uint32_t i;
    bool ff = true;
    bool zero = true;
    for (i = 0; i < n; i++) {
        ff = ff && (b[i] & 0xFFu) == 0xFFu;
        zero = zero && (b[i] & 0xFFu) == 0u;
    }
    return ff || zero;
}

static bool same4(const uint16_t *b, const uint16_t *m)
{
    return (b[0] & 0xFFu) == m[0] && (b[1] & 0xFFu) == m[1] && (b[2] & 0xFFu) == m[2] && (b[3] & 0xFFu) == m[3];
}

/* where an image is read from: memory (mem != 0, n octets) or an NV slot at an offset */
typedef struct {
    const ob_nv_t *nv;
    uint16_t slot;
    uint32_t base;
    const uint16_t *mem;
    uint32_t n;
} src_t;

/* 0 ok, else OB_CAL_LENGTH (memory too short) or OB_CAL_NV_ERROR */
static int16_t src_read(const src_t *s, uint32_t off, uint16_t *buf, uint32_t n)
{
    uint32_t i;
    if (s->mem != 0) {
        if (off > s->n || n > s->n - off) {
            return OB_CAL_LENGTH;
        }
        for (i = 0; i < n; i++) {
            buf[i] = (uint16_t)(s->mem[off + i] & 0xFFu);
        }
        return 0;
    }
    if (s->nv->read(s->nv->ctx, s->slot, s->base + off, buf, n) != 0) {
        return OB_CAL_NV_ERROR;
    }
    for (i = 0; i < n; i++) {
        buf[i] &= 0xFFu;
    }
    return 0;
}

static int16_t decode(ob_calimage_t *out, const src_t *src, int16_t *bad_param)
{
    uint16_t h[OB_CAL_HEADER_LEN];
    uint16_t b[CHUNK];
    uint32_t n_params;
    uint32_t body;
    uint32_t off;
    uint32_t crc;
    uint32_t i;
    uint32_t name_len;
    int16_t r;
    float *pv = (float *)(void *)&out->params; /* OB_N_PARAMS floats in table order */
    *bad_param = -1;
    if (src->mem != 0 && src->n < OB_CAL_HEADER_LEN + 4u) {
        if (src->n == 0u || erased(src->mem, src->n < OB_CAL_HEADER_LEN ? src->n : OB_CAL_HEADER_LEN)) {
            return OB_CAL_EMPTY;
        }
        return OB_CAL_LENGTH;
    }
    r = src_read(src, 0u, h, OB_CAL_HEADER_LEN);
    if (r != 0) {
        return r;
    }
    if (erased(h, OB_CAL_HEADER_LEN)) {
        return OB_CAL_EMPTY;
    }
    if (!same4(h, IMAGE_MAGIC)) {
        return OB_CAL_MAGIC;
    }
    if (get_u16(h + 4) != OB_CAL_FORMAT_VERSION) {
        return OB_CAL_VERSION;
    }
    n_params = get_u16(h + 6);
    body = OB_CAL_HEADER_LEN + 4u * n_params;
    if (src->mem != 0 ? src->n != body + 4u : n_params > (uint32_t)OB_N_PARAMS) {
        return OB_CAL_LENGTH;
    }
    crc = ob_crc32_update(0u, h, OB_CAL_HEADER_LEN);
    for (off = OB_CAL_HEADER_LEN; off < body; off += CHUNK) {
        uint32_t k = body - off < CHUNK ? body - off : CHUNK;
        r = src_read(src, off, b, k);
        if (r != 0) {
            return r;
        }
        crc = ob_crc32_update(crc, b, k);
    }
    r = src_read(src, body, b, 4u);
    if (r != 0) {
        return r;
    }
    if (get_u32(b) != crc) {
        return OB_CAL_CRC;
    }
    if (n_params != (uint32_t)OB_N_PARAMS || get_u32(h + 8) != ob_calimage_table_hash()) {
        return OB_CAL_TABLE;
    }
    out->machine_id = get_u32(h + 12);
    out->flags = get_u32(h + 16);
    if ((out->flags & ~OB_CAL_FLAG_IDENTIFIED) != 0UL) {
        return OB_CAL_IDENTITY;
    }
    name_len = OB_CAL_MACHINE_LEN;
    for (i = 0; i < OB_CAL_MACHINE_LEN; i++) {
        out->machine[i] = h[20u + i];
        if (name_len == OB_CAL_MACHINE_LEN && h[20u + i] == 0u) {
            name_len = i;
        } else if (name_len < OB_CAL_MACHINE_LEN && h[20u + i] != 0u) {
            return OB_CAL_IDENTITY; /* not NUL padded */
        }
    }
    if (name_len > 0u && ob_crc32_update(0u, out->machine, name_len) != out->machine_id) {
        return OB_CAL_IDENTITY;
    }
    for (i = 0; i < (uint32_t)OB_N_PARAMS; i++) {
        f32_bits_t v;
        const ob_param_spec_t *s = &OB_PARAM_SPECS[i];
        r = src_read(src, OB_CAL_HEADER_LEN + 4u * i, b, 4u);
        if (r != 0) {
            return r;
        }
        v.u = get_u32(b);
        if (!ob_isfinite(v.f) || !(v.f >= s->lo && v.f <= s->hi) || (s->integer && v.f != (float)ob_choice(v.f))) {
            *bad_param = (int16_t)i;
            return OB_CAL_PARAMS;
        }
        pv[i] = v.f;
    }
    *bad_param = ob_params_validate(&out->params); /* the linkage over the stroke */
    return *bad_param < 0 ? OB_CAL_OK : OB_CAL_PARAMS;
}

int16_t ob_calimage_decode(ob_calimage_t *out, const uint16_t *octets, uint32_t n, int16_t *bad_param)
{
    src_t s;
    s.nv = 0;
    s.slot = 0;
    s.base = 0;
    s.mem = octets;
    s.n = n;
    return decode(out, &s, bad_param);
}

uint32_t ob_calimage_encode(const ob_calimage_t *img, uint16_t *octets)
{
    const float *pv = (const float *)(const void *)&img->params;
    uint32_t i;
    for (i = 0; i < 4u; i++) {
        octets[i] = IMAGE_MAGIC[i];
    }
    put_u16(octets + 4, OB_CAL_FORMAT_VERSION);
    put_u16(octets + 6, (uint32_t)OB_N_PARAMS);
    put_u32(octets + 8, ob_calimage_table_hash());
    put_u32(octets + 12, img->machine_id);
    put_u32(octets + 16, img->flags);
    for (i = 0; i < OB_CAL_MACHINE_LEN; i++) {
        octets[20u + i] = (uint16_t)(img->machine[i] & 0xFFu);
    }
    for (i = 0; i < (uint32_t)OB_N_PARAMS; i++) {
        f32_bits_t v;
        v.f = pv[i];
        put_u32(octets + OB_CAL_HEADER_LEN + 4u * i, v.u);
    }
    put_u32(octets + OB_CAL_IMAGE_LEN - 4u, ob_crc32_update(0u, octets, OB_CAL_IMAGE_LEN - 4u));
    return OB_CAL_IMAGE_LEN;
}

int16_t ob_calimage_check_machine(const ob_calimage_t *img, uint32_t node_machine_id)
{
    return img->machine_id == 0UL || img->machine_id == node_machine_id ? OB_CAL_OK : OB_CAL_MACHINE;
}

/* the slot header: OB_CAL_OK with *seq, or why it is not usable */
static int16_t slot_header(const ob_nv_t *nv, uint16_t slot, uint32_t *seq)
{
    uint16_t h[OB_CAL_SLOT_HEADER_LEN];
    if (nv->read(nv->ctx, slot, 0u, h, OB_CAL_SLOT_HEADER_LEN) != 0) {
        return OB_CAL_NV_ERROR;
    }
    if (erased(h, OB_CAL_SLOT_HEADER_LEN)) {
        return OB_CAL_EMPTY;
    }
    if (!same4(h, SLOT_MAGIC)) {
        return OB_CAL_MAGIC;
    }
    if (ob_crc32_update(0u, h, 8u) != get_u32(h + 8)) {
        return OB_CAL_CRC;
    }
    *seq = get_u32(h + 4);
    return OB_CAL_OK;
}

/* sequence a is later than b (serial-number arithmetic: a wrap of the counter is harmless) */
static bool later(uint32_t a, uint32_t b)
{
    return a != b && (a - b) < 0x80000000UL;
}

int16_t ob_calstore_load(ob_calstore_t *st, ob_calimage_t *img, const ob_nv_t *nv)
{
    ob_calimage_t cand;
    uint32_t seq[2] = {0u, 0u};
    bool head[2] = {false, false};
    int16_t bad[2] = {-1, -1};
    int16_t k;
    int16_t best = -1;
    int16_t report = -1;
    for (k = 0; k < 2; k++) {
        int16_t r = slot_header(nv, (uint16_t)k, &seq[k]);
        head[k] = r == OB_CAL_OK;
        if (head[k]) {
            src_t s;
            s.nv = nv;
            s.slot = (uint16_t)k;
            s.base = OB_CAL_SLOT_HEADER_LEN;
            s.mem = 0;
            s.n = 0;
            r = decode(&cand, &s, &bad[k]);
            if (r == OB_CAL_OK && (best < 0 || later(seq[k], seq[best]))) {
                best = k;
                *img = cand;
            }
        }
        st->slot_status[k] = r;
    }
    st->slot = best;
    st->param_index = -1;
    if (best >= 0) {
        st->status = OB_CAL_OK;
        st->sequence = seq[best];
        return OB_CAL_OK;
    }
    /* nothing valid: report the slot written last (a valid header with the later sequence), else the first
     * slot that holds anything */
    for (k = 0; k < 2; k++) {
        if (head[k] && (report < 0 || later(seq[k], seq[report]))) {
            report = k;
        }
    }
    if (report < 0) {
        report = st->slot_status[0] != OB_CAL_EMPTY ? 0 : 1;
    }
    st->status = st->slot_status[report];
    st->sequence = head[0] || head[1] ? seq[report] : 0u;
    st->param_index = bad[report];
    return st->status;
}

int16_t ob_calstore_write(ob_calstore_t *st, const ob_nv_t *nv, const uint16_t *image)
{
    ob_calimage_t img;
    ob_calstore_t after;
    uint16_t h[OB_CAL_SLOT_HEADER_LEN];
    uint16_t target;
    uint32_t i;
    int16_t bad;
    int16_t r = ob_calimage_decode(&img, image, OB_CAL_IMAGE_LEN, &bad);
    if (r != OB_CAL_OK) {
        return r; /* never store an image the reader would refuse */
    }
    target = st->slot == 0 ? 1u : 0u;
    for (i = 0; i < 4u; i++) {
        h[i] = SLOT_MAGIC[i];
    }
    put_u32(h + 4, st->sequence + 1u);
    put_u32(h + 8, ob_crc32_update(0u, h, 8u));
    /* the image first, the header last: cut short anywhere, this slot does not decode (or keeps its old,
     * earlier sequence) and the image in force stays in force */
    if (nv->write(nv->ctx, target, OB_CAL_SLOT_HEADER_LEN, image, OB_CAL_IMAGE_LEN) != 0
        || nv->write(nv->ctx, target, 0u, h, OB_CAL_SLOT_HEADER_LEN) != 0) {
        return OB_CAL_NV_ERROR;
    }
    r = ob_calstore_load(&after, &img, nv);
    if (r != OB_CAL_OK || after.slot != (int16_t)target) {
        return r != OB_CAL_OK ? r : OB_CAL_NV_ERROR;
    }
    *st = after;
    return OB_CAL_OK;
}
