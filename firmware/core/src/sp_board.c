/* sp_board.c - board link framing and messages (docs/serial_protocol.md), byte for byte as
 * src/prism_ecu/sources/board_framing.py, board_messages.py and board_link.py. */
#include <math.h>
#include <string.h>

#include "sp_board.h"

/* ---- CRC-32C: reflected polynomial 0x82F63B78, init and xorout 0xFFFFFFFF (bitwise: no
 * table in RAM/flash; the STM32H723 has a CRC unit for the board build) ---------------------- */
uint32_t sp_crc32c(uint32_t crc, const uint8_t *data, size_t n)
{
    uint32_t c = crc ^ 0xFFFFFFFFu;
    size_t i;
    int k;
    for (i = 0; i < n; i++) {
        c ^= data[i];
        for (k = 0; k < 8; k++) c = (c & 1u) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
    }
    return c ^ 0xFFFFFFFFu;
}

/* ---- COBS ---------------------------------------------------------------------------------- */
sp_status_t sp_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_len)
{
    size_t code_at = 0, o = 1, i;
    uint8_t code = 1;
    if (out == NULL || out_len == NULL || (n > 0 && in == NULL)) return SP_E_ARG;
    if (cap < 1) return SP_E_BUFFER;
    for (i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
            if (code_at >= cap) return SP_E_BUFFER;
        } else {
            if (o >= cap) return SP_E_BUFFER;
            out[o++] = in[i];
            code++;
            if (code == 0xFF) {
                out[code_at] = code;
                code = 1;
                if (i + 1 == n) { /* canonical: a final full 254-byte run has no trailing 01 */
                    *out_len = o;
                    return SP_OK;
                }
                code_at = o++;
                if (code_at >= cap) return SP_E_BUFFER;
            }
        }
    }
    out[code_at] = code;
    *out_len = o;
    return SP_OK;
}

sp_status_t sp_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_len)
{
    size_t i = 0, o = 0, end, j;
    if (in == NULL || out == NULL || out_len == NULL) return SP_E_ARG;
    if (n == 0) return SP_E_FRAMING;
    for (j = 0; j < n; j++)
        if (in[j] == 0) return SP_E_FRAMING;
    while (i < n) {
        uint8_t code = in[i];
        end = i + code;
        if (end > n) return SP_E_FRAMING; /* a block running past the end */
        for (j = i + 1; j < end; j++) {
            if (o >= cap) return SP_E_BUFFER;
            out[o++] = in[j];
        }
        i = end;
        if (code != 0xFF && i < n) {
            if (o >= cap) return SP_E_BUFFER;
            out[o++] = 0;
        }
    }
    *out_len = o;
    return SP_OK;
}

/* ---- little-endian field helpers ---------------------------------------------------------- */
static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}
static void put_u64(uint8_t *p, uint64_t v)
{
    put_u32(p, (uint32_t)v);
    put_u32(p + 4, (uint32_t)(v >> 32));
}
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static uint64_t get_u64(const uint8_t *p) { return (uint64_t)get_u32(p) | ((uint64_t)get_u32(p + 4) << 32); }
/* two's complement conversions without implementation-defined casts */
static uint32_t from_i32(int32_t v) { return v < 0 ? (uint32_t)(-(v + 1)) ^ 0xFFFFFFFFu : (uint32_t)v; }
static int32_t to_i32(uint32_t u)
{
    return u & 0x80000000u ? -(int32_t)(u ^ 0xFFFFFFFFu) - 1 : (int32_t)u;
}
static uint16_t from_i16(int16_t v) { return v < 0 ? (uint16_t)((uint16_t)(-(v + 1)) ^ 0xFFFFu) : (uint16_t)v; }
static int16_t to_i16(uint16_t u)
{
    return (int16_t)(u & 0x8000u ? -(int32_t)(u ^ 0xFFFFu) - 1 : (int32_t)u);
}
static uint64_t from_i64(int64_t v)
{
    return v < 0 ? (uint64_t)(-(v + 1)) ^ 0xFFFFFFFFFFFFFFFFull : (uint64_t)v;
}
static int64_t to_i64(uint64_t u)
{
    return u & 0x8000000000000000ull ? -(int64_t)(u ^ 0xFFFFFFFFFFFFFFFFull) - 1 : (int64_t)u;
}

/* ---- payloads ------------------------------------------------------------------------------ */
static size_t fixed_size(uint8_t type)
{
    switch (type) {
    case SP_BOARD_MSG_BOARD_INFO: return 37;
    case SP_BOARD_MSG_IMU_SAMPLE: return 36;
    case SP_BOARD_MSG_ATTITUDE: return 24;
    case SP_BOARD_MSG_STATUS: return 47;
    case SP_BOARD_MSG_ACK: return 3;
    case SP_BOARD_MSG_POI: return 64;
    case SP_BOARD_MSG_HELLO: return 2;
    case SP_BOARD_MSG_SET_YAW: return 4;
    case SP_BOARD_MSG_SET_FILTER: return 5;
    case SP_BOARD_MSG_START_CALIBRATION: return 3;
    case SP_BOARD_MSG_SET_LEVER_ARMS: return 24;
    case SP_BOARD_MSG_SET_HELMERT: return 64;
    case SP_BOARD_MSG_SET_FUSION: return 7;
    default: return 0;
    }
}

size_t sp_board_payload_size(const sp_board_msg_t *m)
{
    if (m->type == SP_BOARD_MSG_RTS_LINE) return 14u + m->u.rts_line.line_len;
    return fixed_size(m->type);
}

sp_status_t sp_board_payload_write(const sp_board_msg_t *m, uint8_t *p, size_t cap, size_t *out_len)
{
    size_t n, i;
    if (m == NULL || p == NULL || out_len == NULL) return SP_E_ARG;
    if (m->type == SP_BOARD_MSG_RTS_LINE &&
        (m->u.rts_line.line_len < 1 || m->u.rts_line.line_len > SP_BOARD_MAX_RTS_LINE))
        return SP_E_LENGTH;
    n = sp_board_payload_size(m);
    if (n == 0) return SP_E_UNKNOWN_MSG;
    if (cap < n) return SP_E_BUFFER;
    switch (m->type) {
    case SP_BOARD_MSG_BOARD_INFO: {
        const sp_board_info_t *b = &m->u.board_info;
        p[0] = b->protocol_major; p[1] = b->protocol_minor; p[2] = b->fw_major;
        p[3] = b->fw_minor; p[4] = b->fw_patch;
        put_u32(p + 5, b->fw_build);
        memcpy(p + 9, b->board_uid, SP_BOARD_UID_SIZE);
        p[21] = b->hw_revision; p[22] = b->imu_type;
        put_u16(p + 23, b->imu_rate_raw); put_u16(p + 25, b->attitude_rate_raw);
        put_u16(p + 27, b->status_period_ms);
        put_u32(p + 29, b->rts_baud); put_u32(p + 33, b->boot_id);
        break;
    }
    case SP_BOARD_MSG_IMU_SAMPLE: {
        const sp_board_imu_sample_t *s = &m->u.imu_sample;
        put_u64(p, s->t_us);
        for (i = 0; i < 3; i++) put_u32(p + 8 + 4 * i, from_i32(s->gyro_raw[i]));
        for (i = 0; i < 3; i++) put_u32(p + 20 + 4 * i, from_i32(s->accel_raw[i]));
        put_u16(p + 32, from_i16(s->temp_raw));
        put_u16(p + 34, s->status);
        break;
    }
    case SP_BOARD_MSG_ATTITUDE: {
        const sp_board_attitude_t *a = &m->u.attitude;
        put_u64(p, a->t_us);
        put_u32(p + 8, from_i32(a->roll_raw)); put_u32(p + 12, from_i32(a->pitch_raw));
        put_u32(p + 16, from_i32(a->yaw_raw));
        put_u16(p + 20, a->alpha_dyn_raw); put_u16(p + 22, a->status);
        break;
    }
    case SP_BOARD_MSG_RTS_LINE: {
        const sp_board_rts_line_t *r = &m->u.rts_line;
        put_u64(p, r->t_start_us); put_u32(p + 8, r->duration_us);
        p[12] = r->port; p[13] = r->flags;
        memcpy(p + 14, r->line, r->line_len);
        break;
    }
    case SP_BOARD_MSG_STATUS: {
        const sp_board_status_t *s = &m->u.status;
        put_u64(p, s->uptime_us);
        put_u32(p + 8, s->boot_id); put_u32(p + 12, s->imu_samples);
        put_u32(p + 16, s->dropped_samples); put_u32(p + 20, s->imu_errors);
        put_u32(p + 24, s->tx_dropped_frames); put_u32(p + 28, s->rts_lines);
        put_u32(p + 32, s->rts_errors); put_u32(p + 36, s->rx_frames);
        put_u32(p + 40, s->rx_errors); put_u16(p + 44, s->flags); p[46] = s->reset_cause;
        break;
    }
    case SP_BOARD_MSG_ACK:
        p[0] = m->u.ack.cmd_type; p[1] = m->u.ack.cmd_seq; p[2] = m->u.ack.result;
        break;
    case SP_BOARD_MSG_POI: {
        const sp_board_poi_t *q = &m->u.poi;
        put_u64(p, q->t_us);
        put_u64(p + 8, from_i64(q->x_n_raw)); put_u64(p + 16, from_i64(q->y_n_raw));
        put_u64(p + 24, from_i64(q->z_n_raw));
        put_u32(p + 32, q->sigma_x_n_raw); put_u32(p + 36, q->sigma_y_n_raw);
        put_u32(p + 40, q->sigma_z_n_raw);
        put_u32(p + 44, from_i32(q->roll_raw)); put_u32(p + 48, from_i32(q->pitch_raw));
        put_u32(p + 52, from_i32(q->yaw_raw));
        put_u32(p + 56, q->rts_age_us);
        p[60] = q->quality; p[61] = q->estimator; put_u16(p + 62, q->flags);
        break;
    }
    case SP_BOARD_MSG_HELLO:
        p[0] = m->u.hello.protocol_major; p[1] = m->u.hello.protocol_minor;
        break;
    case SP_BOARD_MSG_SET_YAW:
        put_u32(p, from_i32(m->u.set_yaw.yaw_raw));
        break;
    case SP_BOARD_MSG_SET_FILTER:
        put_u16(p, m->u.set_filter.alpha_base_raw);
        put_u16(p + 2, m->u.set_filter.delta_a_threshold_raw);
        p[4] = m->u.set_filter.flags;
        break;
    case SP_BOARD_MSG_START_CALIBRATION:
        p[0] = m->u.start_calibration.kind;
        put_u16(p + 1, m->u.start_calibration.n_samples);
        break;
    case SP_BOARD_MSG_SET_LEVER_ARMS: {
        const sp_board_set_lever_arms_t *l = &m->u.set_lever_arms;
        put_u32(p, from_i32(l->prism_x_raw)); put_u32(p + 4, from_i32(l->prism_y_raw));
        put_u32(p + 8, from_i32(l->prism_z_raw)); put_u32(p + 12, from_i32(l->poi_x_raw));
        put_u32(p + 16, from_i32(l->poi_y_raw)); put_u32(p + 20, from_i32(l->poi_z_raw));
        break;
    }
    case SP_BOARD_MSG_SET_HELMERT: {
        const sp_board_set_helmert_t *h = &m->u.set_helmert;
        put_u32(p, from_i32(h->scale_ppb));
        for (i = 0; i < 9; i++) put_u32(p + 4 + 4 * i, from_i32(h->R_raw[i]));
        for (i = 0; i < 3; i++) put_u64(p + 40 + 8 * i, from_i64(h->t_raw[i]));
        break;
    }
    case SP_BOARD_MSG_SET_FUSION:
        p[0] = m->u.set_fusion.estimator; p[1] = m->u.set_fusion.mode;
        put_u32(p + 2, m->u.set_fusion.rts_latency_us); p[6] = m->u.set_fusion.flags;
        break;
    default: return SP_E_UNKNOWN_MSG;
    }
    *out_len = n;
    return SP_OK;
}

sp_status_t sp_board_payload_parse(uint8_t type, const uint8_t *p, size_t n, sp_board_msg_t *m)
{
    size_t i;
    if (m == NULL || (n > 0 && p == NULL)) return SP_E_ARG;
    if (type == SP_BOARD_MSG_RTS_LINE) {
        if (!(n > 14 && n <= 14u + SP_BOARD_MAX_RTS_LINE)) return SP_E_LENGTH;
    } else if (fixed_size(type) == 0) {
        return SP_E_UNKNOWN_MSG;
    } else if (n != fixed_size(type)) {
        return SP_E_LENGTH;
    }
    memset(&m->u, 0, sizeof m->u);
    m->type = type;
    switch (type) {
    case SP_BOARD_MSG_BOARD_INFO: {
        sp_board_info_t *b = &m->u.board_info;
        b->protocol_major = p[0]; b->protocol_minor = p[1]; b->fw_major = p[2];
        b->fw_minor = p[3]; b->fw_patch = p[4]; b->fw_build = get_u32(p + 5);
        memcpy(b->board_uid, p + 9, SP_BOARD_UID_SIZE);
        b->hw_revision = p[21]; b->imu_type = p[22];
        b->imu_rate_raw = get_u16(p + 23); b->attitude_rate_raw = get_u16(p + 25);
        b->status_period_ms = get_u16(p + 27);
        b->rts_baud = get_u32(p + 29); b->boot_id = get_u32(p + 33);
        break;
    }
    case SP_BOARD_MSG_IMU_SAMPLE: {
        sp_board_imu_sample_t *s = &m->u.imu_sample;
        s->t_us = get_u64(p);
        for (i = 0; i < 3; i++) s->gyro_raw[i] = to_i32(get_u32(p + 8 + 4 * i));
        for (i = 0; i < 3; i++) s->accel_raw[i] = to_i32(get_u32(p + 20 + 4 * i));
        s->temp_raw = to_i16(get_u16(p + 32));
        s->status = get_u16(p + 34);
        break;
    }
    case SP_BOARD_MSG_ATTITUDE: {
        sp_board_attitude_t *a = &m->u.attitude;
        a->t_us = get_u64(p);
        a->roll_raw = to_i32(get_u32(p + 8)); a->pitch_raw = to_i32(get_u32(p + 12));
        a->yaw_raw = to_i32(get_u32(p + 16));
        a->alpha_dyn_raw = get_u16(p + 20); a->status = get_u16(p + 22);
        break;
    }
    case SP_BOARD_MSG_RTS_LINE: {
        sp_board_rts_line_t *r = &m->u.rts_line;
        r->t_start_us = get_u64(p); r->duration_us = get_u32(p + 8);
        r->port = p[12]; r->flags = p[13];
        r->line_len = (uint16_t)(n - 14);
        memcpy(r->line, p + 14, n - 14);
        break;
    }
    case SP_BOARD_MSG_STATUS: {
        sp_board_status_t *s = &m->u.status;
        s->uptime_us = get_u64(p);
        s->boot_id = get_u32(p + 8); s->imu_samples = get_u32(p + 12);
        s->dropped_samples = get_u32(p + 16); s->imu_errors = get_u32(p + 20);
        s->tx_dropped_frames = get_u32(p + 24); s->rts_lines = get_u32(p + 28);
        s->rts_errors = get_u32(p + 32); s->rx_frames = get_u32(p + 36);
        s->rx_errors = get_u32(p + 40); s->flags = get_u16(p + 44); s->reset_cause = p[46];
        break;
    }
    case SP_BOARD_MSG_ACK:
        m->u.ack.cmd_type = p[0]; m->u.ack.cmd_seq = p[1]; m->u.ack.result = p[2];
        break;
    case SP_BOARD_MSG_POI: {
        sp_board_poi_t *q = &m->u.poi;
        q->t_us = get_u64(p);
        q->x_n_raw = to_i64(get_u64(p + 8)); q->y_n_raw = to_i64(get_u64(p + 16));
        q->z_n_raw = to_i64(get_u64(p + 24));
        q->sigma_x_n_raw = get_u32(p + 32); q->sigma_y_n_raw = get_u32(p + 36);
        q->sigma_z_n_raw = get_u32(p + 40);
        q->roll_raw = to_i32(get_u32(p + 44)); q->pitch_raw = to_i32(get_u32(p + 48));
        q->yaw_raw = to_i32(get_u32(p + 52));
        q->rts_age_us = get_u32(p + 56);
        q->quality = p[60]; q->estimator = p[61]; q->flags = get_u16(p + 62);
        break;
    }
    case SP_BOARD_MSG_HELLO:
        m->u.hello.protocol_major = p[0]; m->u.hello.protocol_minor = p[1];
        break;
    case SP_BOARD_MSG_SET_YAW:
        m->u.set_yaw.yaw_raw = to_i32(get_u32(p));
        break;
    case SP_BOARD_MSG_SET_FILTER:
        m->u.set_filter.alpha_base_raw = get_u16(p);
        m->u.set_filter.delta_a_threshold_raw = get_u16(p + 2);
        m->u.set_filter.flags = p[4];
        break;
    case SP_BOARD_MSG_START_CALIBRATION:
        m->u.start_calibration.kind = p[0];
        m->u.start_calibration.n_samples = get_u16(p + 1);
        break;
    case SP_BOARD_MSG_SET_LEVER_ARMS: {
        sp_board_set_lever_arms_t *l = &m->u.set_lever_arms;
        l->prism_x_raw = to_i32(get_u32(p)); l->prism_y_raw = to_i32(get_u32(p + 4));
        l->prism_z_raw = to_i32(get_u32(p + 8)); l->poi_x_raw = to_i32(get_u32(p + 12));
        l->poi_y_raw = to_i32(get_u32(p + 16)); l->poi_z_raw = to_i32(get_u32(p + 20));
        break;
    }
    case SP_BOARD_MSG_SET_HELMERT: {
        sp_board_set_helmert_t *h = &m->u.set_helmert;
        h->scale_ppb = to_i32(get_u32(p));
        for (i = 0; i < 9; i++) h->R_raw[i] = to_i32(get_u32(p + 4 + 4 * i));
        for (i = 0; i < 3; i++) h->t_raw[i] = to_i64(get_u64(p + 40 + 8 * i));
        break;
    }
    case SP_BOARD_MSG_SET_FUSION:
        m->u.set_fusion.estimator = p[0]; m->u.set_fusion.mode = p[1];
        m->u.set_fusion.rts_latency_us = get_u32(p + 2); m->u.set_fusion.flags = p[6];
        break;
    default: return SP_E_UNKNOWN_MSG;
    }
    return SP_OK;
}

/* ---- fusion settings commands: range checks (3.9) ------------------------------------------ */
static double norm3_raw(int32_t x, int32_t y, int32_t z, double lsb)
{
    double a = x * lsb, b = y * lsb, c = z * lsb;
    return sqrt(a * a + b * b + c * c);
}

uint8_t sp_board_command_refusal(const sp_board_msg_t *m)
{
    int i, j, k;
    if (m == NULL) return SP_BOARD_ACK_INVALID_ARGUMENT;
    switch (m->type) {
    case SP_BOARD_MSG_SET_LEVER_ARMS: {
        const sp_board_set_lever_arms_t *l = &m->u.set_lever_arms;
        if (norm3_raw(l->prism_x_raw, l->prism_y_raw, l->prism_z_raw, 1e-6) > 20.0 ||
            norm3_raw(l->poi_x_raw, l->poi_y_raw, l->poi_z_raw, 1e-6) > 20.0)
            return SP_BOARD_ACK_LEVER_ARM_OUT_OF_RANGE;
        return SP_BOARD_ACK_OK;
    }
    case SP_BOARD_MSG_SET_HELMERT: {
        const sp_board_set_helmert_t *h = &m->u.set_helmert;
        double R[9], det;
        if (fabs(h->scale_ppb * 1e-9) > 1e-3) return SP_BOARD_ACK_SCALE_OUT_OF_RANGE;
        for (i = 0; i < 9; i++) R[i] = h->R_raw[i] * 1e-9;
        for (i = 0; i < 3; i++) /* R R^T = I within 1e-6 */
            for (j = 0; j < 3; j++) {
                double acc = 0.0;
                for (k = 0; k < 3; k++) acc += R[3 * i + k] * R[3 * j + k];
                if (fabs(acc - (i == j ? 1.0 : 0.0)) > 1e-6) return SP_BOARD_ACK_NOT_A_ROTATION;
            }
        det = R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
              R[2] * (R[3] * R[7] - R[4] * R[6]);
        if (!(det > 0.0)) return SP_BOARD_ACK_NOT_A_ROTATION;
        for (i = 0; i < 3; i++)
            if (h->t_raw[i] > 1000000000000LL || h->t_raw[i] < -1000000000000LL)
                return SP_BOARD_ACK_TRANSLATION_OUT_OF_RANGE; /* 1e7 m in 1e-5 m */
        return SP_BOARD_ACK_OK;
    }
    case SP_BOARD_MSG_SET_FUSION: {
        const sp_board_set_fusion_t *f = &m->u.set_fusion;
        if (f->estimator > 1) return SP_BOARD_ACK_UNKNOWN_ESTIMATOR;
        if (f->mode > 2) return SP_BOARD_ACK_UNKNOWN_MODE;
        if (f->rts_latency_us > 2000000u) return SP_BOARD_ACK_LATENCY_OUT_OF_RANGE;
        if (f->flags != 0) return SP_BOARD_ACK_INVALID_ARGUMENT;
        return SP_BOARD_ACK_OK;
    }
    default: return SP_BOARD_ACK_OK;
    }
}

/* ---- frames -------------------------------------------------------------------------------- */
sp_status_t sp_board_encode(const sp_board_msg_t *m, uint8_t seq, uint8_t *out, size_t cap,
                            size_t *out_len)
{
    uint8_t body[SP_BOARD_MAX_RAW_FRAME];
    size_t n, enc;
    sp_status_t st;
    if (m == NULL || out == NULL || out_len == NULL) return SP_E_ARG;
    st = sp_board_payload_write(m, body + SP_BOARD_HEADER_SIZE, SP_BOARD_MAX_PAYLOAD, &n);
    if (st != SP_OK) return st;
    body[0] = SP_BOARD_PROTOCOL_VERSION;
    body[1] = m->type;
    body[2] = seq;
    put_u16(body + 3, (uint16_t)n);
    n += SP_BOARD_HEADER_SIZE;
    put_u32(body + n, sp_crc32c(0, body, n));
    n += SP_BOARD_CRC_SIZE;
    if (cap < 2) return SP_E_BUFFER;
    out[0] = 0;
    st = sp_cobs_encode(body, n, out + 1, cap - 2, &enc);
    if (st != SP_OK) return st;
    out[1 + enc] = 0;
    *out_len = enc + 2;
    return SP_OK;
}

void sp_board_decoder_init(sp_board_decoder_t *d)
{
    memset(d, 0, sizeof *d);
    d->last_seq = -1;
    d->counters.last_foreign_version = -1;
}

void sp_board_decoder_resync(sp_board_decoder_t *d) { d->last_seq = -1; }

void sp_board_decoder_reset(sp_board_decoder_t *d)
{
    d->len = 0;
    d->discard = 0;
    d->last_seq = -1;
}

static void track_seq(sp_board_decoder_t *d, uint8_t type, uint8_t seq)
{
    int last = d->last_seq;
    unsigned gap;
    d->last_seq = seq;
    if (last < 0 || (type == SP_BOARD_MSG_BOARD_INFO && seq == 0)) return;
    gap = ((unsigned)seq - (unsigned)last - 1u) & 0xFFu;
    if (gap == 0xFFu) {
        d->counters.duplicates++;
    } else if (gap) {
        d->counters.seq_gaps++;
        d->counters.lost_frames += gap;
    }
}

/* The checks of docs/serial_protocol.md 2.4 on one chunk; 1 if *m was delivered. */
static int handle_chunk(sp_board_decoder_t *d, sp_board_msg_t *m)
{
    uint8_t body[SP_BOARD_MAX_ENCODED_FRAME];
    size_t n;
    sp_board_counters_t *c = &d->counters;
    uint16_t length;
    if (sp_cobs_decode(d->buf, d->len, body, sizeof body, &n) != SP_OK) {
        c->cobs_errors++;
        return 0;
    }
    if (n < SP_BOARD_HEADER_SIZE + SP_BOARD_CRC_SIZE) {
        c->bad_length++;
        return 0;
    }
    if (sp_crc32c(0, body, n - SP_BOARD_CRC_SIZE) != get_u32(body + n - SP_BOARD_CRC_SIZE)) {
        c->crc_errors++;
        return 0;
    }
    length = get_u16(body + 3);
    if (length != n - SP_BOARD_HEADER_SIZE - SP_BOARD_CRC_SIZE) {
        c->bad_length++;
        return 0;
    }
    if (body[0] != SP_BOARD_PROTOCOL_VERSION) {
        c->version_mismatch++;
        c->last_foreign_version = body[0];
        return 0;
    }
    track_seq(d, body[1], body[2]);
    switch (sp_board_payload_parse(body[1], body + SP_BOARD_HEADER_SIZE, length, m)) {
    case SP_OK: break;
    case SP_E_UNKNOWN_MSG: c->unknown_type++; return 0;
    default: c->bad_length++; return 0;
    }
    m->seq = body[2];
    c->frames_ok++;
    return 1;
}

int sp_board_decoder_feed(sp_board_decoder_t *d, const uint8_t *data, size_t n, size_t *consumed,
                          sp_board_msg_t *m)
{
    size_t i;
    int got = 0;
    for (i = 0; i < n && !got; i++) {
        uint8_t b = data[i];
        if (b != 0) {
            if (d->discard) continue;
            if (d->len >= SP_BOARD_MAX_ENCODED_FRAME) { /* no valid frame is longer */
                d->counters.oversize++;
                d->discard = 1;
                d->len = 0;
                continue;
            }
            d->buf[d->len++] = b;
            continue;
        }
        if (d->discard) { /* the delimiter ending an oversize chunk */
            d->discard = 0;
            d->len = 0;
            continue;
        }
        if (d->len == 0) continue; /* back-to-back delimiters: idle */
        got = handle_chunk(d, m);
        d->len = 0;
    }
    d->counters.bytes_in += (uint32_t)i;
    if (consumed != NULL) *consumed = i;
    return got;
}
