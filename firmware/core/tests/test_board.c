/* test_board.c - the board link in C: CRC-32C and COBS vectors of docs/serial_protocol.md
 * 2.1/2.2, every byte-exact frame of its section 7 (encode and decode), and the streaming
 * decoder's counters on bad input (one counter per rejected chunk, as the Python decoder). */
#include <string.h>

#include "sp_board.h"
#include "sp_test.h"

/* docs/serial_protocol.md section 7, "wire" lines, verbatim */
static const uint8_t wire_board_info[] = {
    0x00, 0x03, 0x01, 0x01, 0x02, 0x25, 0x02, 0x01, 0x01, 0x1b, 0x03, 0x01, 0x4d, 0x3c, 0x2b, 0x1a,
    0x10, 0x11, 0x12, 0x13, 0x14, 0x15, 0x16, 0x17, 0x18, 0x19, 0x1a, 0x1b, 0x02, 0x01, 0x10, 0x27,
    0x10, 0x27, 0xe8, 0x03, 0x03, 0xc2, 0x01, 0x09, 0xef, 0xbe, 0xad, 0xde, 0x66, 0xb7, 0xcd, 0x79,
    0x00};
static const uint8_t wire_imu_sample[] = {
    0x00, 0x05, 0x01, 0x02, 0x07, 0x24, 0x04, 0x87, 0xd6, 0x12, 0x01, 0x01, 0x01, 0x01, 0x04, 0xa0,
    0x86, 0x01, 0x08, 0xc0, 0xf2, 0xfc, 0xff, 0x40, 0x4b, 0x4c, 0x04, 0xa0, 0x86, 0x01, 0x08, 0xc0,
    0xf2, 0xfc, 0xff, 0x50, 0xb0, 0x95, 0x03, 0xf6, 0x09, 0x06, 0x01, 0x5d, 0xcd, 0x46, 0xf2, 0x00};
static const uint8_t wire_attitude[] = {
    0x00, 0x05, 0x01, 0x03, 0x08, 0x18, 0x04, 0x87, 0xd6, 0x12, 0x01, 0x01, 0x01, 0x01, 0x04, 0x40,
    0x42, 0x0f, 0x08, 0xe0, 0x5e, 0xf8, 0xff, 0xc0, 0xe1, 0xe4, 0x04, 0x28, 0x23, 0x03, 0x05, 0x1f,
    0xcf, 0x26, 0x88, 0x00};
static const uint8_t wire_rts_line[] = {
    0x00, 0x05, 0x01, 0x04, 0x09, 0x50, 0x04, 0x80, 0x4f, 0x12, 0x01, 0x01, 0x01, 0x01, 0x03, 0xdd,
    0x32, 0x01, 0x01, 0x01, 0x47, 0x31, 0x31, 0x30, 0x30, 0x30, 0x31, 0x2b, 0x30, 0x30, 0x30, 0x30,
    0x30, 0x30, 0x30, 0x31, 0x20, 0x32, 0x31, 0x2e, 0x33, 0x32, 0x34, 0x2b, 0x32, 0x34, 0x39, 0x34,
    0x33, 0x30, 0x33, 0x30, 0x20, 0x32, 0x32, 0x2e, 0x33, 0x32, 0x34, 0x2b, 0x30, 0x38, 0x33, 0x33,
    0x36, 0x32, 0x33, 0x37, 0x20, 0x33, 0x31, 0x2e, 0x2e, 0x30, 0x36, 0x2b, 0x30, 0x30, 0x30, 0x37,
    0x33, 0x34, 0x39, 0x33, 0x20, 0x0d, 0x0a, 0x90, 0xe8, 0x98, 0x14, 0x00};
static const uint8_t wire_status[] = {
    0x00, 0x05, 0x01, 0x05, 0x0a, 0x2f, 0x01, 0x04, 0x87, 0x93, 0x03, 0x01, 0x01, 0x01, 0x07, 0xef,
    0xbe, 0xad, 0xde, 0x70, 0x17, 0x01, 0x02, 0x02, 0x01, 0x01, 0x02, 0x01, 0x01, 0x01, 0x01, 0x01,
    0x01, 0x01, 0x03, 0x2c, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x02, 0x04, 0x01, 0x01, 0x01, 0x01,
    0x01, 0x01, 0x02, 0x2d, 0x01, 0x05, 0x58, 0x0e, 0x29, 0xd0, 0x00};
static const uint8_t wire_ack[] = {
    0x00, 0x05, 0x01, 0x06, 0x0b, 0x03, 0x03, 0x83, 0x02, 0x05, 0x03, 0xb7, 0x37, 0xea, 0x00};
static const uint8_t wire_hello[] = {
    0x00, 0x03, 0x01, 0x81, 0x02, 0x02, 0x02, 0x01, 0x05, 0x9c, 0x21, 0xc0, 0x8c, 0x00};
static const uint8_t wire_set_yaw[] = {
    0x00, 0x05, 0x01, 0x82, 0x01, 0x04, 0x09, 0xc5, 0x50, 0x10, 0xff, 0x6e, 0x9b, 0x4a, 0x49, 0x00};
static const uint8_t wire_set_filter[] = {
    0x00, 0x05, 0x01, 0x83, 0x02, 0x05, 0x05, 0x28, 0x23, 0xe8, 0x03, 0x05, 0xfd, 0x28, 0xaf, 0x02,
    0x00};
static const uint8_t wire_start_calibration[] = {
    0x00, 0x05, 0x01, 0x84, 0x03, 0x03, 0x01, 0x07, 0xe8, 0x03, 0x15, 0x90, 0x0e, 0x1c, 0x00};

static const uint8_t wire_poi[] = { /* section 7, POI (protocol 1.1) */
    0x00, 0x05, 0x01, 0x07, 0x0c, 0x40, 0x04, 0x80, 0x84, 0x1e, 0x01, 0x01, 0x01, 0x01, 0x05, 0x15,
    0xcd, 0x5b, 0x07, 0x01, 0x01, 0x01, 0x0c, 0xc1, 0x4b, 0x69, 0xff, 0xff, 0xff, 0xff, 0xff, 0x52,
    0xb3, 0x45, 0x01, 0x01, 0x01, 0x01, 0x03, 0x90, 0x01, 0x01, 0x03, 0xf4, 0x01, 0x01, 0x03, 0xb0,
    0x04, 0x01, 0x04, 0x40, 0x42, 0x0f, 0x08, 0xe0, 0x5e, 0xf8, 0xff, 0xc0, 0xe1, 0xe4, 0x03, 0x30,
    0x75, 0x01, 0x04, 0x03, 0x01, 0x29, 0x05, 0x5d, 0x55, 0xf7, 0x4d, 0x00};

static const uint8_t wire_set_lever_arms[] = { /* section 7 (protocol 1.2) */
    0x00, 0x05, 0x01, 0x85, 0x04, 0x18, 0x03, 0xe0, 0x2e, 0x01, 0x08, 0x30, 0x7b, 0xff, 0xff, 0x90,
    0xd0, 0x03, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x09, 0xc0, 0x88, 0xe4, 0xff, 0xbb,
    0xc7, 0x8a, 0x3e, 0x00};
static const uint8_t wire_set_helmert[] = { /* section 7 (protocol 1.2) */
    0x00, 0x05, 0x01, 0x86, 0x05, 0x40, 0x02, 0x0c, 0x01, 0x01, 0x09, 0xe2, 0xd8, 0x4e, 0x34, 0xfd,
    0x8b, 0x6c, 0xe3, 0x01, 0x01, 0x01, 0x09, 0x03, 0x74, 0x93, 0x1c, 0xe2, 0xd8, 0x4e, 0x34, 0x01,
    0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x04, 0xca, 0x9a, 0x3b, 0x05,
    0x28, 0x35, 0x89, 0x3c, 0x01, 0x01, 0x01, 0x05, 0xb0, 0x8e, 0xf0, 0x1b, 0x01, 0x01, 0x05, 0x40,
    0xa5, 0xae, 0x02, 0x01, 0x01, 0x01, 0x05, 0x50, 0x36, 0x14, 0xbd, 0x00};
static const uint8_t wire_set_fusion[] = { /* section 7 (protocol 1.2) */
    0x00, 0x05, 0x01, 0x87, 0x06, 0x07, 0x02, 0x01, 0x03, 0x20, 0x4e, 0x01, 0x01, 0x05, 0x59, 0xb6,
    0x6c, 0x8a, 0x00};
static const uint8_t wire_ack_refusal[] = { /* section 7 (protocol 1.2) */
    0x00, 0x05, 0x01, 0x06, 0x0d, 0x03, 0x08, 0x86, 0x05, 0x0a, 0xae, 0xf7, 0x5e, 0xa9, 0x00};

static const char GSI8[] = "110001+00000001 21.324+24943030 22.324+08336237 31..06+00073493 \r\n";

/* the messages of section 7, field by field */
static int example(int i, sp_board_msg_t *m, uint8_t *seq, const uint8_t **wire, size_t *n)
{
    memset(m, 0, sizeof *m);
    switch (i) {
    case 0: {
        sp_board_info_t *b = &m->u.board_info;
        int k;
        m->type = SP_BOARD_MSG_BOARD_INFO; *seq = 0; *wire = wire_board_info; *n = sizeof wire_board_info;
        b->protocol_major = 1; b->fw_minor = 3; b->fw_patch = 1; b->fw_build = 0x1A2B3C4Du;
        for (k = 0; k < 12; k++) b->board_uid[k] = (uint8_t)(0x10 + k);
        b->hw_revision = 2; b->imu_type = 1; b->imu_rate_raw = 10000; b->attitude_rate_raw = 10000;
        b->status_period_ms = 1000; b->rts_baud = 115200; b->boot_id = 0xDEADBEEFu;
        return 1;
    }
    case 1: {
        sp_board_imu_sample_t *s = &m->u.imu_sample;
        m->type = SP_BOARD_MSG_IMU_SAMPLE; *seq = 7; *wire = wire_imu_sample; *n = sizeof wire_imu_sample;
        s->t_us = 1234567; s->gyro_raw[0] = 100000; s->gyro_raw[1] = -200000; s->gyro_raw[2] = 5000000;
        s->accel_raw[0] = 100000; s->accel_raw[1] = -200000; s->accel_raw[2] = 9810000;
        s->temp_raw = 2550; s->status = 1u << 8;
        return 1;
    }
    case 2: {
        sp_board_attitude_t *a = &m->u.attitude;
        m->type = SP_BOARD_MSG_ATTITUDE; *seq = 8; *wire = wire_attitude; *n = sizeof wire_attitude;
        a->t_us = 1234567; a->roll_raw = 1000000; a->pitch_raw = -500000; a->yaw_raw = 15000000;
        a->alpha_dyn_raw = 9000; a->status = 3;
        return 1;
    }
    case 3: {
        sp_board_rts_line_t *r = &m->u.rts_line;
        m->type = SP_BOARD_MSG_RTS_LINE; *seq = 9; *wire = wire_rts_line; *n = sizeof wire_rts_line;
        r->t_start_us = 1200000; r->duration_us = 13021;
        r->line_len = (uint16_t)(sizeof GSI8 - 1);
        memcpy(r->line, GSI8, sizeof GSI8 - 1);
        return 1;
    }
    case 4: {
        sp_board_status_t *s = &m->u.status;
        m->type = SP_BOARD_MSG_STATUS; *seq = 10; *wire = wire_status; *n = sizeof wire_status;
        s->uptime_us = 60000000u; s->boot_id = 0xDEADBEEFu; s->imu_samples = 6000;
        s->dropped_samples = 2; s->imu_errors = 1; s->rts_lines = 300; s->rx_frames = 4;
        s->flags = 1 | 4 | 8 | 32;
        return 1;
    }
    case 5:
        m->type = SP_BOARD_MSG_ACK; *seq = 11; *wire = wire_ack; *n = sizeof wire_ack;
        m->u.ack.cmd_type = 0x83; m->u.ack.cmd_seq = 2; m->u.ack.result = 0;
        return 1;
    case 6:
        m->type = SP_BOARD_MSG_HELLO; *seq = 0; *wire = wire_hello; *n = sizeof wire_hello;
        m->u.hello.protocol_major = 1;
        return 1;
    case 7:
        m->type = SP_BOARD_MSG_SET_YAW; *seq = 1; *wire = wire_set_yaw; *n = sizeof wire_set_yaw;
        m->u.set_yaw.yaw_raw = -15707963;
        return 1;
    case 8:
        m->type = SP_BOARD_MSG_SET_FILTER; *seq = 2; *wire = wire_set_filter; *n = sizeof wire_set_filter;
        m->u.set_filter.alpha_base_raw = 9000; m->u.set_filter.delta_a_threshold_raw = 1000;
        return 1;
    case 9:
        m->type = SP_BOARD_MSG_START_CALIBRATION; *seq = 3; *wire = wire_start_calibration;
        *n = sizeof wire_start_calibration;
        m->u.start_calibration.n_samples = 1000;
        return 1;
    case 10: {
        sp_board_poi_t *q = &m->u.poi;
        m->type = SP_BOARD_MSG_POI; *seq = 12; *wire = wire_poi; *n = sizeof wire_poi;
        q->t_us = 2000000; q->x_n_raw = 123456789; q->y_n_raw = -9876543; q->z_n_raw = 4567890;
        q->sigma_x_n_raw = 400; q->sigma_y_n_raw = 500; q->sigma_z_n_raw = 1200;
        q->roll_raw = 1000000; q->pitch_raw = -500000; q->yaw_raw = 15000000;
        q->rts_age_us = 30000; q->quality = 3; q->estimator = 1; q->flags = 1 | 8 | 32;
        return 1;
    }
    case 11: {
        sp_board_set_lever_arms_t *l = &m->u.set_lever_arms;
        m->type = SP_BOARD_MSG_SET_LEVER_ARMS; *seq = 4; *wire = wire_set_lever_arms;
        *n = sizeof wire_set_lever_arms;
        l->prism_x_raw = 12000; l->prism_y_raw = -34000; l->prism_z_raw = 250000;
        l->poi_z_raw = -1800000;
        return 1;
    }
    case 12: {
        sp_board_set_helmert_t *h = &m->u.set_helmert;
        static const int32_t R[9] = {877582562, -479425539, 0, 479425539, 877582562, 0, 0, 0,
                                     1000000000};
        int k;
        m->type = SP_BOARD_MSG_SET_HELMERT; *seq = 5; *wire = wire_set_helmert;
        *n = sizeof wire_set_helmert;
        h->scale_ppb = 12;
        for (k = 0; k < 9; k++) h->R_raw[k] = R[k];
        h->t_raw[0] = 260000000000LL; h->t_raw[1] = 120000000000LL; h->t_raw[2] = 45000000;
        return 1;
    }
    case 13:
        m->type = SP_BOARD_MSG_SET_FUSION; *seq = 6; *wire = wire_set_fusion;
        *n = sizeof wire_set_fusion;
        m->u.set_fusion.estimator = 1; m->u.set_fusion.rts_latency_us = 20000;
        return 1;
    case 14:
        m->type = SP_BOARD_MSG_ACK; *seq = 13; *wire = wire_ack_refusal;
        *n = sizeof wire_ack_refusal;
        m->u.ack.cmd_type = SP_BOARD_MSG_SET_HELMERT; m->u.ack.cmd_seq = 5;
        m->u.ack.result = SP_BOARD_ACK_NOT_A_ROTATION;
        return 1;
    default: return 0;
    }
}

SP_TEST(test_crc32c_check_values)
{
    static const uint8_t check[] = "123456789";
    uint8_t zeros[32], ones[32];
    memset(zeros, 0, sizeof zeros);
    memset(ones, 0xFF, sizeof ones);
    SP_CHECK_INT(sp_crc32c(0, check, 9), 0xE3069283u);
    SP_CHECK_INT(sp_crc32c(sp_crc32c(0, check, 4), check + 4, 5), 0xE3069283u); /* continued */
    SP_CHECK_INT(sp_crc32c(0, zeros, 32), 0x8A9136AAu);
    SP_CHECK_INT(sp_crc32c(0, ones, 32), 0x62A8AB43u);
}

static int cobs_round_trip(const uint8_t *in, size_t n, const uint8_t *expect, size_t en)
{
    uint8_t out[600], back[600];
    size_t len, blen;
    if (sp_cobs_encode(in, n, out, sizeof out, &len) != SP_OK || len != en) return 0;
    if (memcmp(out, expect, en) != 0) return 0;
    if (sp_cobs_decode(out, len, back, sizeof back, &blen) != SP_OK || blen != n) return 0;
    return n == 0 || memcmp(back, in, n) == 0;
}

SP_TEST(test_cobs_table_of_section_2_1)
{
    uint8_t in[300] = {0}, ex[300], bad[3] = {0x05, 0x11, 0x22};
    size_t k, n;
    const uint8_t e0[] = {0x01}, i1[] = {0x00}, e1[] = {0x01, 0x01};
    const uint8_t i2[] = {0x11, 0x22, 0x00, 0x33}, e2[] = {0x03, 0x11, 0x22, 0x02, 0x33};
    const uint8_t i3[] = {0x11, 0x00, 0x00, 0x00}, e3[] = {0x02, 0x11, 0x01, 0x01, 0x01};
    const uint8_t trailing01[] = {0x02, 0x11, 0x01};
    SP_CHECK(cobs_round_trip(in, 0, e0, 1));
    SP_CHECK(cobs_round_trip(i1, 1, e1, 2));
    SP_CHECK(cobs_round_trip(i2, 4, e2, 5));
    SP_CHECK(cobs_round_trip(i3, 4, e3, 5));
    for (k = 0; k < 254; k++) in[k] = (uint8_t)(k + 1); /* 01 .. FE */
    ex[0] = 0xFF; memcpy(ex + 1, in, 254);
    SP_CHECK(cobs_round_trip(in, 254, ex, 255)); /* canonical: no trailing 01 */
    in[0] = 0; for (k = 1; k < 255; k++) in[k] = (uint8_t)k; /* 00 01 .. FE */
    ex[0] = 0x01; ex[1] = 0xFF; memcpy(ex + 2, in + 1, 254);
    SP_CHECK(cobs_round_trip(in, 255, ex, 256));
    for (k = 0; k < 255; k++) in[k] = (uint8_t)(k + 1); /* 01 .. FE FF */
    ex[0] = 0xFF; memcpy(ex + 1, in, 254); ex[255] = 0x02; ex[256] = 0xFF;
    SP_CHECK(cobs_round_trip(in, 255, ex, 257));
    memset(in, 0x11, 254); in[254] = 0; /* 254 x 11, 00 */
    ex[0] = 0xFF; memset(ex + 1, 0x11, 254); ex[255] = 0x01; ex[256] = 0x01;
    SP_CHECK(cobs_round_trip(in, 255, ex, 257));
    SP_CHECK_INT(sp_cobs_decode(bad, 3, ex, sizeof ex, &n), SP_E_FRAMING); /* past the end */
    SP_CHECK_INT(sp_cobs_decode(trailing01, 3, ex, sizeof ex, &n), SP_OK);  /* non-canonical 01 */
    SP_CHECK_INT(n, 2);
}

SP_TEST(test_every_example_of_section_7_encodes_byte_exact)
{
    sp_board_msg_t m;
    uint8_t seq, out[SP_BOARD_MAX_WIRE_FRAME];
    const uint8_t *wire;
    size_t n, len;
    int i;
    for (i = 0; example(i, &m, &seq, &wire, &n); i++) {
        SP_CHECK_INT(sp_board_encode(&m, seq, out, sizeof out, &len), SP_OK);
        SP_CHECK_INT(len, n);
        SP_CHECK_BYTES(out, wire, n);
    }
    SP_CHECK_INT(i, 15);
}

SP_TEST(test_every_example_of_section_7_decodes_in_one_stream)
{
    sp_board_decoder_t d;
    sp_board_msg_t m, got;
    uint8_t seq;
    const uint8_t *wire;
    size_t n, used;
    int i;
    sp_board_decoder_init(&d);
    for (i = 0; example(i, &m, &seq, &wire, &n); i++) {
        size_t off = 0;
        int delivered = 0;
        while (off < n) { /* byte by byte: a stream split anywhere */
            if (sp_board_decoder_feed(&d, wire + off, 1, &used, &got)) delivered++;
            off += used;
        }
        SP_CHECK_INT(delivered, 1);
        SP_CHECK_INT(got.type, m.type);
        SP_CHECK_INT(got.seq, seq);
        SP_CHECK_BYTES(&got.u, &m.u, sp_board_payload_size(&m) > 0 ? sizeof m.u : 0);
    }
    SP_CHECK_INT(d.counters.frames_ok, 15);
    SP_CHECK_INT(d.counters.crc_errors + d.counters.cobs_errors + d.counters.bad_length, 0);
}

static sp_board_counters_t feed_all(const uint8_t *data, size_t n, int *delivered)
{
    sp_board_decoder_t d;
    sp_board_msg_t m;
    size_t off = 0, used;
    sp_board_decoder_init(&d);
    *delivered = 0;
    while (off < n) {
        if (sp_board_decoder_feed(&d, data + off, n - off, &used, &m)) (*delivered)++;
        off += used;
    }
    return d.counters;
}

SP_TEST(test_each_bad_chunk_lands_in_one_counter)
{
    uint8_t buf[1400];
    size_t n = sizeof wire_ack;
    int delivered;
    sp_board_counters_t c;
    sp_board_msg_t m;
    uint8_t out[64];
    size_t len;
    /* CRC: flip a payload byte of ACK */
    memcpy(buf, wire_ack, n); buf[8] ^= 0x01;
    c = feed_all(buf, n, &delivered);
    SP_CHECK(delivered == 0 && c.crc_errors == 1 && c.cobs_errors == 0);
    /* COBS: a block running past the end */
    { const uint8_t b[] = {0x00, 0x09, 0x01, 0x02, 0x00}; c = feed_all(b, sizeof b, &delivered); }
    SP_CHECK(delivered == 0 && c.cobs_errors == 1);
    /* too short (valid COBS of 3 bytes) */
    { const uint8_t b[] = {0x00, 0x04, 0x01, 0x02, 0x03, 0x00}; c = feed_all(b, sizeof b, &delivered); }
    SP_CHECK(delivered == 0 && c.bad_length == 1);
    /* oversize: 600 non-zero bytes, then a good frame right after the delimiter */
    memset(buf, 0x11, 600); buf[600] = 0; memcpy(buf + 601, wire_ack, n);
    c = feed_all(buf, 601 + n, &delivered);
    SP_CHECK(delivered == 1 && c.oversize == 1 && c.frames_ok == 1);
    /* unknown type, foreign version and a wrong payload size, each CRC-valid */
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_ACK;
    (void)sp_board_encode(&m, 0, out, sizeof out, &len);
    {
        /* re-frame ACK's body with type 0x7E / version 2 / length of HELLO */
        uint8_t body[32], wire[40];
        size_t bl, wl;
        uint32_t crc;
        int variant;
        for (variant = 0; variant < 3; variant++) {
            (void)sp_cobs_decode(out + 1, len - 2, body, sizeof body, &bl);
            if (variant == 0) body[1] = 0x7E;
            if (variant == 1) body[0] = 2;
            if (variant == 2) body[1] = SP_BOARD_MSG_HELLO; /* HELLO is 2 bytes, this has 3 */
            crc = sp_crc32c(0, body, bl - 4);
            body[bl - 4] = (uint8_t)crc; body[bl - 3] = (uint8_t)(crc >> 8);
            body[bl - 2] = (uint8_t)(crc >> 16); body[bl - 1] = (uint8_t)(crc >> 24);
            wire[0] = 0;
            (void)sp_cobs_encode(body, bl, wire + 1, sizeof wire - 2, &wl);
            wire[wl + 1] = 0;
            c = feed_all(wire, wl + 2, &delivered);
            SP_CHECK_INT(delivered, 0);
            if (variant == 0) SP_CHECK_INT(c.unknown_type, 1);
            if (variant == 1) SP_CHECK(c.version_mismatch == 1 && c.last_foreign_version == 2);
            if (variant == 2) SP_CHECK_INT(c.bad_length, 1);
        }
    }
}

SP_TEST(test_sequence_gaps_duplicates_and_boot)
{
    sp_board_msg_t m;
    uint8_t buf[6 * 20];
    size_t off = 0, len;
    int delivered;
    const uint8_t seqs[6] = {5, 6, 9, 9, 0, 1}; /* gap of 2, a duplicate, then ... */
    sp_board_counters_t c;
    int i;
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_ACK;
    for (i = 0; i < 6; i++) {
        m.type = (uint8_t)(i == 4 ? SP_BOARD_MSG_HELLO : SP_BOARD_MSG_ACK);
        (void)sp_board_encode(&m, seqs[i], buf + off, sizeof buf - off, &len);
        off += len;
    }
    c = feed_all(buf, off, &delivered);
    SP_CHECK_INT(delivered, 6);
    SP_CHECK_INT(c.seq_gaps, 2);        /* 6 -> 9 and 9 -> 0 (a HELLO, not a boot) */
    SP_CHECK_INT(c.lost_frames, 2 + 246);
    SP_CHECK_INT(c.duplicates, 1);
}

SP_TEST(test_random_bytes_never_deliver_a_wrong_message)
{
    /* xorshift noise with frames of section 7 spliced in: every delivered message must be one
     * of the examples (a random chunk passing COBS + length + CRC-32C: p ~ 2^-32 each) */
    uint8_t buf[4096];
    uint32_t x = 2463534242u;
    sp_board_decoder_t d;
    sp_board_msg_t m, ex;
    uint8_t seq;
    const uint8_t *wire;
    size_t n, off, used, k;
    int round, i, good = 0, spliced = 0;
    sp_board_decoder_init(&d);
    for (round = 0; round < 200; round++) {
        for (k = 0; k < sizeof buf; k++) {
            x ^= x << 13; x ^= x >> 17; x ^= x << 5;
            buf[k] = (uint8_t)(x & 0xFF);
            if ((x >> 8) % 7 == 0) buf[k] = 0; /* plenty of delimiters */
        }
        i = (int)(x % 10);
        (void)example(i, &ex, &seq, &wire, &n);
        memcpy(buf + 1000 + (x >> 20) % 1000, wire, n);
        spliced++;
        for (off = 0; off < sizeof buf; off += used) {
            if (sp_board_decoder_feed(&d, buf + off, sizeof buf - off, &used, &m)) {
                int j, match = 0;
                for (j = 0; j < 10; j++) {
                    (void)example(j, &ex, &seq, &wire, &n);
                    if (m.type == ex.type && memcmp(&m.u, &ex.u, sizeof m.u) == 0) match = 1;
                }
                SP_CHECK(match);
                good++;
            }
        }
    }
    SP_CHECK_INT(good, spliced); /* each spliced frame survives the garbage around it */
    SP_CHECK(d.counters.crc_errors + d.counters.cobs_errors + d.counters.bad_length > 1000);
}

/* the refusals of section 3.9: each reason, and the examples accepted */
SP_TEST(test_fusion_command_refusals)
{
    sp_board_msg_t m;
    uint8_t seq;
    const uint8_t *wire;
    size_t n;
    int i;
    for (i = 11; i <= 13; i++) {
        SP_CHECK(example(i, &m, &seq, &wire, &n));
        SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_OK);
    }
    example(11, &m, &seq, &wire, &n);
    m.u.set_lever_arms.poi_x_raw = 12000000; m.u.set_lever_arms.poi_y_raw = 12000000;
    m.u.set_lever_arms.poi_z_raw = 12000000; /* 20.8 m */
    SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_LEVER_ARM_OUT_OF_RANGE);
    m.u.set_lever_arms.poi_y_raw = 0; m.u.set_lever_arms.poi_z_raw = 0;
    m.u.set_lever_arms.poi_x_raw = 20000000; /* the limit itself is accepted */
    SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_OK);
    example(12, &m, &seq, &wire, &n);
    m.u.set_helmert.scale_ppb = 1000001;
    SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_SCALE_OUT_OF_RANGE);
    m.u.set_helmert.scale_ppb = -1000000;
    SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_OK);
    m.u.set_helmert.R_raw[8] = -1000000000; /* a reflection: orthonormal, det -1 */
    SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_NOT_A_ROTATION);
    m.u.set_helmert.R_raw[8] = 1000003000; /* 6e-6 off orthonormal */
    SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_NOT_A_ROTATION);
    m.u.set_helmert.R_raw[8] = 1000000000;
    m.u.set_helmert.t_raw[2] = -1000000000001LL;
    SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_TRANSLATION_OUT_OF_RANGE);
    example(13, &m, &seq, &wire, &n);
    m.u.set_fusion.estimator = 2;
    SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_UNKNOWN_ESTIMATOR);
    m.u.set_fusion.estimator = 0; m.u.set_fusion.mode = 3;
    SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_UNKNOWN_MODE);
    m.u.set_fusion.mode = 2; m.u.set_fusion.rts_latency_us = 2000001;
    SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_LATENCY_OUT_OF_RANGE);
    m.u.set_fusion.rts_latency_us = 2000000; m.u.set_fusion.flags = 0x80;
    SP_CHECK_INT(sp_board_command_refusal(&m), SP_BOARD_ACK_INVALID_ARGUMENT);
}

SP_TEST_MAIN("test_board", SP_CASE(test_fusion_command_refusals), SP_CASE(test_crc32c_check_values), SP_CASE(test_cobs_table_of_section_2_1),
             SP_CASE(test_every_example_of_section_7_encodes_byte_exact),
             SP_CASE(test_every_example_of_section_7_decodes_in_one_stream),
             SP_CASE(test_each_bad_chunk_lands_in_one_counter),
             SP_CASE(test_sequence_gaps_duplicates_and_boot),
             SP_CASE(test_random_bytes_never_deliver_a_wrong_message))
