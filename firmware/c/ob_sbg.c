/* sbgECom stream parser and records (see ob_sbg.h; the Python twin is hal/sbg.py). */
#include <stddef.h>

#include "ob_sbg.h"

#define OB_SBG_SYNC1 0xFFu
#define OB_SBG_SYNC2 0x5Au
#define OB_SBG_ETX 0x33u

/* CRC-16/KERMIT (poly 0x8408 reflected): entry i is the CRC of octet i from 0 (hal.sbg.CRC16_TABLE) */
static const uint16_t OB_SBG_CRC16_TABLE[256] = {
    0x0000u, 0x1189u, 0x2312u, 0x329Bu, 0x4624u, 0x57ADu, 0x6536u, 0x74BFu,
    0x8C48u, 0x9DC1u, 0xAF5Au, 0xBED3u, 0xCA6Cu, 0xDBE5u, 0xE97Eu, 0xF8F7u,
    0x1081u, 0x0108u, 0x3393u, 0x221Au, 0x56A5u, 0x472Cu, 0x75B7u, 0x643Eu,
    0x9CC9u, 0x8D40u, 0xBFDBu, 0xAE52u, 0xDAEDu, 0xCB64u, 0xF9FFu, 0xE876u,
    0x2102u, 0x308Bu, 0x0210u, 0x1399u, 0x6726u, 0x76AFu, 0x4434u, 0x55BDu,
    0xAD4Au, 0xBCC3u, 0x8E58u, 0x9FD1u, 0xEB6Eu, 0xFAE7u, 0xC87Cu, 0xD9F5u,
    0x3183u, 0x200Au, 0x1291u, 0x0318u, 0x77A7u, 0x662Eu, 0x54B5u, 0x453Cu,
    0xBDCBu, 0xAC42u, 0x9ED9u, 0x8F50u, 0xFBEFu, 0xEA66u, 0xD8FDu, 0xC974u,
    0x4204u, 0x538Du, 0x6116u, 0x709Fu, 0x0420u, 0x15A9u, 0x2732u, 0x36BBu,
    0xCE4Cu, 0xDFC5u, 0xED5Eu, 0xFCD7u, 0x8868u, 0x99E1u, 0xAB7Au, 0xBAF3u,
    0x5285u, 0x430Cu, 0x7197u, 0x601Eu, 0x14A1u, 0x0528u, 0x37B3u, 0x263Au,
    0xDECDu, 0xCF44u, 0xFDDFu, 0xEC56u, 0x98E9u, 0x8960u, 0xBBFBu, 0xAA72u,
    0x6306u, 0x728Fu, 0x4014u, 0x519Du, 0x2522u, 0x34ABu, 0x0630u, 0x17B9u,
    0xEF4Eu, 0xFEC7u, 0xCC5Cu, 0xDDD5u, 0xA96Au, 0xB8E3u, 0x8A78u, 0x9BF1u,
    0x7387u, 0x620Eu, 0x5095u, 0x411Cu, 0x35A3u, 0x242Au, 0x16B1u, 0x0738u,
    0xFFCFu, 0xEE46u, 0xDCDDu, 0xCD54u, 0xB9EBu, 0xA862u, 0x9AF9u, 0x8B70u,
    0x8408u, 0x9581u, 0xA71Au, 0xB693u, 0xC22Cu, 0xD3A5u, 0xE13Eu, 0xF0B7u,
    0x0840u, 0x19C9u, 0x2B52u, 0x3ADBu, 0x4E64u, 0x5FEDu, 0x6D76u, 0x7CFFu,
    0x9489u, 0x8500u, 0xB79Bu, 0xA612u, 0xD2ADu, 0xC324u, 0xF1BFu, 0xE036u,
    0x18C1u, 0x0948u, 0x3BD3u, 0x2A5Au, 0x5EE5u, 0x4F6Cu, 0x7DF7u, 0x6C7Eu,
    0xA50Au, 0xB483u, 0x8618u, 0x9791u, 0xE32Eu, 0xF2A7u, 0xC03Cu, 0xD1B5u,
    0x2942u, 0x38CBu, 0x0A50u, 0x1BD9u, 0x6F66u, 0x7EEFu, 0x4C74u, 0x5DFDu,
    0xB58Bu, 0xA402u, 0x9699u, 0x8710u, 0xF3AFu, 0xE226u, 0xD0BDu, 0xC134u,
    0x39C3u, 0x284Au, 0x1AD1u, 0x0B58u, 0x7FE7u, 0x6E6Eu, 0x5CF5u, 0x4D7Cu,
    0xC60Cu, 0xD785u, 0xE51Eu, 0xF497u, 0x8028u, 0x91A1u, 0xA33Au, 0xB2B3u,
    0x4A44u, 0x5BCDu, 0x6956u, 0x78DFu, 0x0C60u, 0x1DE9u, 0x2F72u, 0x3EFBu,
    0xD68Du, 0xC704u, 0xF59Fu, 0xE416u, 0x90A9u, 0x8120u, 0xB3BBu, 0xA232u,
    0x5AC5u, 0x4B4Cu, 0x79D7u, 0x685Eu, 0x1CE1u, 0x0D68u, 0x3FF3u, 0x2E7Au,
    0xE70Eu, 0xF687u, 0xC41Cu, 0xD595u, 0xA12Au, 0xB0A3u, 0x8238u, 0x93B1u,
    0x6B46u, 0x7ACFu, 0x4854u, 0x59DDu, 0x2D62u, 0x3CEBu, 0x0E70u, 0x1FF9u,
    0xF78Fu, 0xE606u, 0xD49Du, 0xC514u, 0xB1ABu, 0xA022u, 0x92B9u, 0x8330u,
    0x7BC7u, 0x6A4Eu, 0x58D5u, 0x495Cu, 0x3DE3u, 0x2C6Au, 0x1EF1u, 0x0F78u,
};

uint16_t ob_sbg_crc16(uint16_t crc, const uint16_t *bytes, uint16_t n)
{
    uint16_t i;
    for (i = 0u; i < n; i++) {
        crc = (uint16_t)(OB_SBG_CRC16_TABLE[(crc ^ bytes[i]) & 0xFFu] ^ (crc >> 8));
    }
    return crc;
}

int ob_sbg_parser_init(ob_sbg_parser_t *p, uint16_t *buf, uint16_t cap, uint16_t max_payload)
{
    uint16_t maxp = max_payload < OB_SBG_MAX_PAYLOAD ? max_payload : (uint16_t)OB_SBG_MAX_PAYLOAD;
    if (buf == NULL || (uint32_t)cap < (uint32_t)maxp + OB_SBG_OVERHEAD) {
        return -1;
    }
    p->buf = buf;
    p->cap = cap;
    p->len = 0u;
    p->pos = 0u;
    p->max_payload = maxp;
    p->frames = 0u;
    p->crc_errors = 0u;
    p->etx_errors = 0u;
    p->bad_headers = 0u;
    p->bytes_in = 0u;
    p->bytes_dropped = 0u;
    return 0;
}

/* move the unconsumed bytes to the front (invalidates a frame handed out before) */
static void ob_sbg_compact(ob_sbg_parser_t *p)
{
    uint16_t i;
    uint16_t k = (uint16_t)(p->len - p->pos);
    if (p->pos == 0u) {
        return;
    }
    for (i = 0u; i < k; i++) {
        p->buf[i] = p->buf[p->pos + i];
    }
    p->len = k;
    p->pos = 0u;
}

uint16_t ob_sbg_feed(ob_sbg_parser_t *p, const uint16_t *bytes, uint16_t n)
{
    uint16_t i;
    uint16_t room;
    ob_sbg_compact(p);
    room = (uint16_t)(p->cap - p->len);
    if (n > room) {
        n = room;
    }
    for (i = 0u; i < n; i++) {
        p->buf[p->len + i] = (uint16_t)(bytes[i] & 0xFFu);
    }
    p->len = (uint16_t)(p->len + n);
    p->bytes_in += n;
    return n;
}

/* skip the two sync bytes of a refused candidate */
static uint16_t ob_sbg_skip(ob_sbg_parser_t *p, uint16_t pos)
{
    p->bytes_dropped += 2u;
    return (uint16_t)(pos + 2u);
}

/* hal.sbg.SbgParser._scan, one frame at a time: 1 and *f on a valid frame (pos past it); 0 when waiting */
static int ob_sbg_scan(ob_sbg_parser_t *p, ob_sbg_frame_t *f, int final)
{
    const uint16_t *b = p->buf;
    uint16_t n = p->len;
    uint16_t pos = p->pos;
    for (;;) {
        uint16_t i = pos;
        uint16_t length;
        uint32_t end;
        uint16_t crc;
        while ((uint32_t)i + 1u < n && !(b[i] == OB_SBG_SYNC1 && b[i + 1u] == OB_SBG_SYNC2)) {
            i = (uint16_t)(i + 1u);
        }
        if ((uint32_t)i + 1u >= n) { /* no sync pair: keep a trailing FF, it may start one */
            uint16_t keep = (uint16_t)((!final && n > pos && b[n - 1u] == OB_SBG_SYNC1) ? 1u : 0u);
            p->bytes_dropped += (uint32_t)(n - pos - keep);
            pos = (uint16_t)(n - keep);
            break;
        }
        p->bytes_dropped += (uint32_t)(i - pos);
        pos = i;
        if ((uint16_t)(n - pos) < 6u) {
            if (final) {
                pos = ob_sbg_skip(p, pos);
                continue;
            }
            break;
        }
        length = (uint16_t)(b[pos + 4u] | (b[pos + 5u] << 8));
        if (length > p->max_payload || (b[pos + 3u] & 0x80u) != 0u) {
            p->bad_headers += 1u;
            pos = ob_sbg_skip(p, pos);
            continue;
        }
        end = (uint32_t)pos + length + OB_SBG_OVERHEAD;
        if (end > n) {
            if (final) {
                p->bad_headers += 1u;
                pos = ob_sbg_skip(p, pos);
                continue;
            }
            break;
        }
        if (b[end - 1u] != OB_SBG_ETX) {
            p->etx_errors += 1u;
            pos = ob_sbg_skip(p, pos);
            continue;
        }
        crc = ob_sbg_crc16(0u, b + pos + 2u, (uint16_t)(length + 4u));
        if (crc != (uint16_t)(b[end - 3u] | (b[end - 2u] << 8))) {
            p->crc_errors += 1u;
            pos = ob_sbg_skip(p, pos);
            continue;
        }
        p->frames += 1u;
        f->msg = b[pos + 2u];
        f->cls = b[pos + 3u];
        f->length = length;
        f->payload = b + pos + 6u;
        p->pos = (uint16_t)end;
        return 1;
    }
    p->pos = pos;
    ob_sbg_compact(p);
    return 0;
}

int ob_sbg_next(ob_sbg_parser_t *p, ob_sbg_frame_t *f)
{
    return ob_sbg_scan(p, f, 0);
}

int ob_sbg_flush_next(ob_sbg_parser_t *p, ob_sbg_frame_t *f)
{
    if (ob_sbg_scan(p, f, 1)) {
        return 1;
    }
    ob_sbg_reset(p);
    return 0;
}

void ob_sbg_reset(ob_sbg_parser_t *p)
{
    p->bytes_dropped += (uint32_t)(p->len - p->pos);
    p->len = 0u;
    p->pos = 0u;
}

/* ---- little-endian fields ---- */
typedef union {
    float f;
    uint32_t u;
} ob_sbg_fbits_t;

static uint16_t ob_sbg_u16(const uint16_t *b, uint16_t o)
{
    return (uint16_t)((b[o] & 0xFFu) | ((b[o + 1u] & 0xFFu) << 8));
}

static uint32_t ob_sbg_u32(const uint16_t *b, uint16_t o)
{
    return (uint32_t)ob_sbg_u16(b, o) | ((uint32_t)ob_sbg_u16(b, (uint16_t)(o + 2u)) << 16);
}

static int32_t ob_sbg_i32(const uint16_t *b, uint16_t o)
{
    uint32_t u = ob_sbg_u32(b, o);
    return u >= 0x80000000u ? -(int32_t)(~u) - 1 : (int32_t)u;
}

static int32_t ob_sbg_i16(const uint16_t *b, uint16_t o)
{
    uint16_t u = ob_sbg_u16(b, o);
    return u >= 0x8000u ? (int32_t)u - 65536 : (int32_t)u;
}

static float ob_sbg_f32(const uint16_t *b, uint16_t o)
{
    ob_sbg_fbits_t x;
    x.u = ob_sbg_u32(b, o);
    return x.f;
}

static ob_sbg_f64_t ob_sbg_f64(const uint16_t *b, uint16_t o)
{
    ob_sbg_f64_t d;
    d.lo = ob_sbg_u32(b, o);
    d.hi = ob_sbg_u32(b, (uint16_t)(o + 4u));
    return d;
}

float ob_sbg_f64_to_f32(ob_sbg_f64_t d)
{
    ob_sbg_fbits_t x;
    uint32_t sign = d.hi & 0x80000000u;
    int32_t e = (int32_t)((d.hi >> 20) & 0x7FFu);
    uint64_t m = ((uint64_t)(d.hi & 0xFFFFFu) << 32) | d.lo;
    uint32_t shift;
    uint64_t q;
    uint64_t rb;
    uint64_t half;
    if (e == 0x7FF) {
        x.u = sign | 0x7F800000u | (m != 0u ? 0x400000u : 0u);
        return x.f;
    }
    if (e == 0) {
        x.u = sign; /* a binary64 subnormal is far below the smallest float */
        return x.f;
    }
    m |= UINT64_C(1) << 52;
    e -= 1023;
    if (e > 127) {
        x.u = sign | 0x7F800000u;
        return x.f;
    }
    /* keep 24 bits (normal) or fewer (subnormal float) */
    shift = e >= -126 ? 29u : (uint32_t)(29 + (-126 - e));
    if (shift > 54u) {
        x.u = sign;
        return x.f;
    }
    q = m >> shift;
    rb = m & ((UINT64_C(1) << shift) - 1u);
    half = UINT64_C(1) << (shift - 1u);
    if (rb > half || (rb == half && (q & 1u) != 0u)) {
        q += 1u;
    }
    if (e >= -126) {
        if (q == (UINT64_C(1) << 24)) {
            q >>= 1;
            e += 1;
            if (e > 127) {
                x.u = sign | 0x7F800000u;
                return x.f;
            }
        }
        x.u = sign | ((uint32_t)(e + 127) << 23) | (uint32_t)(q & 0x7FFFFFu);
    } else {
        x.u = sign | (uint32_t)q; /* may round up into the smallest normal: the exponent bit carries */
    }
    return x.f;
}

static void ob_sbg_solution(uint32_t *dst, const uint16_t *b, uint16_t o)
{
    *dst = ob_sbg_u32(b, o);
}

/* hal.sbg.decode_payload's minimum sizes */
#define OB_SBG_EULER_MIN 32u
#define OB_SBG_EULER_MAG 40u
#define OB_SBG_IMU_SHORT_MIN 32u
#define OB_SBG_IMU_DATA_MIN 58u
#define OB_SBG_STATUS_MIN 22u
#define OB_SBG_UTC_MIN 21u
#define OB_SBG_UTC_CLOCK 33u
#define OB_SBG_NAV_MIN 72u
#define OB_SBG_QUAT_MIN 36u
#define OB_SBG_QUAT_MAG 44u

uint16_t ob_sbg_decode(const ob_sbg_frame_t *f, ob_sbg_record_t *r)
{
    const uint16_t *b = f->payload;
    uint16_t n = f->length;
    /* cppcheck-suppress variableScope ; the loop index of four cases of the switch below, declared once */
    uint16_t k;
    r->kind = OB_SBG_REC_UNKNOWN;
    r->msg = f->msg;
    r->cls = f->cls;
    r->length = n;
    r->too_short = 0u;
    if (f->cls == OB_SBG_CLASS_LOG_ECOM_0) {
        switch (f->msg) {
        case OB_SBG_LOG_EKF_EULER:
            if (n < OB_SBG_EULER_MIN) {
                break;
            }
            r->kind = OB_SBG_REC_EKF_EULER;
            r->u.euler.ts_us = ob_sbg_u32(b, 0u);
            r->u.euler.roll_rad = ob_sbg_f32(b, 4u);
            r->u.euler.pitch_rad = ob_sbg_f32(b, 8u);
            r->u.euler.yaw_rad = ob_sbg_f32(b, 12u);
            r->u.euler.roll_acc_rad = ob_sbg_f32(b, 16u);
            r->u.euler.pitch_acc_rad = ob_sbg_f32(b, 20u);
            r->u.euler.yaw_acc_rad = ob_sbg_f32(b, 24u);
            ob_sbg_solution(&r->u.euler.solution_status, b, 28u);
            r->u.euler.has_mag = (uint16_t)(n >= OB_SBG_EULER_MAG);
            r->u.euler.mag_decl_rad = n >= OB_SBG_EULER_MAG ? ob_sbg_f32(b, 32u) : 0.0f;
            r->u.euler.mag_incl_rad = n >= OB_SBG_EULER_MAG ? ob_sbg_f32(b, 36u) : 0.0f;
            break;
        case OB_SBG_LOG_IMU_SHORT: {
            float g;
            if (n < OB_SBG_IMU_SHORT_MIN) {
                break;
            }
            r->kind = OB_SBG_REC_IMU_SHORT;
            r->u.imu.ts_us = ob_sbg_u32(b, 0u);
            r->u.imu.imu_status = ob_sbg_u16(b, 4u);
            g = (r->u.imu.imu_status & OB_SBG_IMU_HIGH_SCALE) != 0u ? 1.0f / 12304174.0f : 1.0f / 67108864.0f;
            for (k = 0u; k < 3u; k++) {
                r->u.imu.accel_raw[k] = ob_sbg_i32(b, (uint16_t)(6u + 4u * k));
                r->u.imu.gyro_raw[k] = ob_sbg_i32(b, (uint16_t)(18u + 4u * k));
                r->u.imu.accel_m_s2[k] = (float)r->u.imu.accel_raw[k] * (1.0f / 1048576.0f);
                r->u.imu.gyro_rad_s[k] = (float)r->u.imu.gyro_raw[k] * g;
            }
            r->u.imu.temp_raw = ob_sbg_i16(b, 30u);
            r->u.imu.temperature_c = (float)r->u.imu.temp_raw * (1.0f / 256.0f);
            break;
        }
        case OB_SBG_LOG_IMU_DATA:
            if (n < OB_SBG_IMU_DATA_MIN) {
                break;
            }
            r->kind = OB_SBG_REC_IMU_DATA;
            r->u.imu_data.ts_us = ob_sbg_u32(b, 0u);
            r->u.imu_data.imu_status = ob_sbg_u16(b, 4u);
            for (k = 0u; k < 3u; k++) {
                r->u.imu_data.accel_m_s2[k] = ob_sbg_f32(b, (uint16_t)(6u + 4u * k));
                r->u.imu_data.gyro_rad_s[k] = ob_sbg_f32(b, (uint16_t)(18u + 4u * k));
                r->u.imu_data.delta_vel_m_s2[k] = ob_sbg_f32(b, (uint16_t)(34u + 4u * k));
                r->u.imu_data.delta_angle_rad_s[k] = ob_sbg_f32(b, (uint16_t)(46u + 4u * k));
            }
            r->u.imu_data.temperature_c = ob_sbg_f32(b, 30u);
            break;
        case OB_SBG_LOG_STATUS:
            if (n < OB_SBG_STATUS_MIN) {
                break;
            }
            r->kind = OB_SBG_REC_STATUS;
            r->u.status.ts_us = ob_sbg_u32(b, 0u);
            r->u.status.general_status = ob_sbg_u16(b, 4u);
            r->u.status.com_status_2 = ob_sbg_u16(b, 6u);
            r->u.status.com_status = ob_sbg_u32(b, 8u);
            r->u.status.aiding_status = ob_sbg_u32(b, 12u);
            r->u.status.has_up_time = (uint16_t)(n >= 26u);
            r->u.status.up_time_s = n >= 26u ? ob_sbg_u32(b, 22u) : 0u;
            r->u.status.has_cpu = (uint16_t)(n >= 27u);
            r->u.status.cpu_usage_pct = n >= 27u ? (uint16_t)(b[26] & 0xFFu) : 0u;
            break;
        case OB_SBG_LOG_UTC_TIME:
            if (n < OB_SBG_UTC_MIN) {
                break;
            }
            r->kind = OB_SBG_REC_UTC_TIME;
            r->u.utc.ts_us = ob_sbg_u32(b, 0u);
            r->u.utc.time_status = ob_sbg_u16(b, 4u);
            r->u.utc.clock_state = (uint16_t)((r->u.utc.time_status >> 1) & 0xFu);
            r->u.utc.utc_status = (uint16_t)((r->u.utc.time_status >> 6) & 0xFu);
            r->u.utc.year = ob_sbg_u16(b, 6u);
            r->u.utc.month = (uint16_t)(b[8] & 0xFFu);
            r->u.utc.day = (uint16_t)(b[9] & 0xFFu);
            r->u.utc.hour = (uint16_t)(b[10] & 0xFFu);
            r->u.utc.minute = (uint16_t)(b[11] & 0xFFu);
            r->u.utc.second = (uint16_t)(b[12] & 0xFFu);
            r->u.utc.nanosecond_ns = ob_sbg_i32(b, 13u);
            r->u.utc.gps_tow_ms = ob_sbg_u32(b, 17u);
            r->u.utc.has_clock = (uint16_t)(n >= OB_SBG_UTC_CLOCK);
            r->u.utc.clk_bias_std_s = n >= OB_SBG_UTC_CLOCK ? ob_sbg_f32(b, 21u) : 0.0f;
            r->u.utc.clk_sf_error_std = n >= OB_SBG_UTC_CLOCK ? ob_sbg_f32(b, 25u) : 0.0f;
            r->u.utc.clk_residual_err_s = n >= OB_SBG_UTC_CLOCK ? ob_sbg_f32(b, 29u) : 0.0f;
            break;
        case OB_SBG_LOG_EKF_NAV:
            if (n < OB_SBG_NAV_MIN) {
                break;
            }
            r->kind = OB_SBG_REC_EKF_NAV;
            r->u.nav.ts_us = ob_sbg_u32(b, 0u);
            for (k = 0u; k < 3u; k++) {
                r->u.nav.velocity_m_s[k] = ob_sbg_f32(b, (uint16_t)(4u + 4u * k));
                r->u.nav.velocity_std_m_s[k] = ob_sbg_f32(b, (uint16_t)(16u + 4u * k));
                r->u.nav.position_std_m[k] = ob_sbg_f32(b, (uint16_t)(56u + 4u * k));
            }
            r->u.nav.latitude_deg = ob_sbg_f64(b, 28u);
            r->u.nav.longitude_deg = ob_sbg_f64(b, 36u);
            r->u.nav.altitude_m = ob_sbg_f64(b, 44u);
            r->u.nav.latitude_deg_f = ob_sbg_f64_to_f32(r->u.nav.latitude_deg);
            r->u.nav.longitude_deg_f = ob_sbg_f64_to_f32(r->u.nav.longitude_deg);
            r->u.nav.altitude_m_f = ob_sbg_f64_to_f32(r->u.nav.altitude_m);
            r->u.nav.undulation_m = ob_sbg_f32(b, 52u);
            ob_sbg_solution(&r->u.nav.solution_status, b, 68u);
            break;
        case OB_SBG_LOG_EKF_QUAT:
            if (n < OB_SBG_QUAT_MIN) {
                break;
            }
            r->kind = OB_SBG_REC_EKF_QUAT;
            r->u.quat.ts_us = ob_sbg_u32(b, 0u);
            for (k = 0u; k < 4u; k++) {
                r->u.quat.q[k] = ob_sbg_f32(b, (uint16_t)(4u + 4u * k));
            }
            r->u.quat.roll_acc_rad = ob_sbg_f32(b, 20u);
            r->u.quat.pitch_acc_rad = ob_sbg_f32(b, 24u);
            r->u.quat.yaw_acc_rad = ob_sbg_f32(b, 28u);
            ob_sbg_solution(&r->u.quat.solution_status, b, 32u);
            r->u.quat.has_mag = (uint16_t)(n >= OB_SBG_QUAT_MAG);
            r->u.quat.mag_decl_rad = n >= OB_SBG_QUAT_MAG ? ob_sbg_f32(b, 36u) : 0.0f;
            r->u.quat.mag_incl_rad = n >= OB_SBG_QUAT_MAG ? ob_sbg_f32(b, 40u) : 0.0f;
            break;
        default:
            return r->kind;
        }
        r->too_short = (uint16_t)(r->kind == OB_SBG_REC_UNKNOWN);
    } else if (f->cls == OB_SBG_CLASS_CMD_0) {
        if (f->msg == OB_SBG_CMD_ACK) {
            if (n >= 4u) {
                r->kind = OB_SBG_REC_ACK;
                r->u.ack.acked_msg = (uint16_t)(b[0] & 0xFFu);
                r->u.ack.acked_class = (uint16_t)(b[1] & 0xFFu);
                r->u.ack.error_code = ob_sbg_u16(b, 2u);
            }
        } else if (f->msg == OB_SBG_CMD_OUTPUT_CONF) {
            if (n >= 3u) {
                r->kind = n >= 5u ? OB_SBG_REC_OUTPUT_CONF : OB_SBG_REC_OUTPUT_CONF_GET;
                r->u.conf.port = (uint16_t)(b[0] & 0xFFu);
                r->u.conf.msg = (uint16_t)(b[1] & 0xFFu);
                r->u.conf.cls = (uint16_t)(b[2] & 0xFFu);
                r->u.conf.mode = n >= 5u ? ob_sbg_u16(b, 3u) : 0u;
            }
        } else {
            return r->kind;
        }
        r->too_short = (uint16_t)(r->kind == OB_SBG_REC_UNKNOWN);
    }
    return r->kind;
}

void ob_sbg_unwrap_init(ob_sbg_unwrap_t *u)
{
    u->seen = 0u;
    u->last = 0u;
    u->wraps = 0u;
}

int64_t ob_sbg_unwrap(ob_sbg_unwrap_t *u, uint32_t raw)
{
    if (u->seen != 0u && raw < u->last && u->last - raw > 0x80000000u) {
        u->wraps += 1u;
    } else if (u->seen != 0u && raw > u->last && raw - u->last > 0x80000000u && u->wraps != 0u) {
        return (int64_t)(u->wraps - 1u) * INT64_C(4294967296) + (int64_t)raw; /* late, from before the wrap */
    }
    u->seen = 1u;
    u->last = raw;
    return (int64_t)u->wraps * INT64_C(4294967296) + (int64_t)raw;
}
