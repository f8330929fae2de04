/* test_app.c - the board application on a host HAL: a simulated clock, the SCH16T SPI model, RS-232
 * bytes through the ISR at their times, the board link decoded with sp_board. A level, still pole:
 * start-up, 100 Hz IMU_SAMPLE on time, the ACF's calibration, RTS_LINE stamped with the first
 * byte, the POI after each GSI epoch, a CRC fault kept out of the fusion, host commands. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "sch16t_model.h"
#include "sp_app.h"
#include "sp_test.h"

#define MAX_MSGS 4000

typedef struct {
    uint64_t now;
    model_t imu;
    sp_board_decoder_t dec;
    sp_board_msg_t msgs[MAX_MSGS];
    int n_msgs, n_by_type[256], first_type, first_seq, refuse_link;
    uint8_t host[256];
    size_t host_len;
    uint8_t host2[256]; /* the second link (USB-CDC next to the UART) */
    size_t host2_len;
} rig_t;

static rig_t rig;
static sp_app_t app;

static uint64_t rig_now(void *ctx) { return ((rig_t *)ctx)->now; }

static int rig_write(void *ctx, const uint8_t *frame, size_t n)
{
    rig_t *r = (rig_t *)ctx;
    size_t off = 0, used;
    sp_board_msg_t m;
    if (r->refuse_link) return 0;
    while (off < n) {
        if (sp_board_decoder_feed(&r->dec, frame + off, n - off, &used, &m)) {
            if (r->n_msgs == 0 && r->n_by_type[0] == 0) {
                r->first_type = m.type;
                r->first_seq = m.seq;
            }
            r->n_by_type[m.type]++;
            if (r->n_msgs < MAX_MSGS && m.type != SP_BOARD_MSG_IMU_SAMPLE &&
                m.type != SP_BOARD_MSG_ATTITUDE)
                r->msgs[r->n_msgs++] = m;
            r->n_by_type[0] = 1;
        }
        off += used;
    }
    return 1;
}

static size_t rig_read(void *ctx, uint8_t *buf, size_t cap)
{
    rig_t *r = (rig_t *)ctx;
    size_t n = r->host_len < cap ? r->host_len : cap;
    memcpy(buf, r->host, n);
    memmove(r->host, r->host + n, r->host_len - n);
    r->host_len -= n;
    return n;
}

static size_t rig_read2(void *ctx, uint8_t *buf, size_t cap)
{
    rig_t *r = (rig_t *)ctx;
    size_t n = r->host2_len < cap ? r->host2_len : cap;
    memcpy(buf, r->host2, n);
    memmove(r->host2, r->host2 + n, r->host2_len - n);
    r->host2_len -= n;
    return n;
}

static sp_app_hal_t rig_hal(void)
{
    sp_app_hal_t h;
    h.spi.transfer = model_transfer;
    h.spi.ctx = &rig.imu;
    h.now_us = rig_now;
    h.link_write = rig_write;
    h.link_read = rig_read;
    h.ctx = &rig;
    h.link2_read = NULL;
    return h;
}

static void rig_init(void)
{
    memset(&rig, 0, sizeof rig);
    model_init(&rig.imu);
    rig.imu.data20[SP_SCH16T_ACC_Z2] = 31392; /* +9.81 m/s2 on z: level, at rest */
    rig.imu.data20[SP_SCH16T_TEMP] = 2500 << 4;
    sp_board_decoder_init(&rig.dec);
}

static sp_app_settings_t settings(void)
{
    sp_app_settings_t s;
    sp_app_default_settings(&s);
    s.lever_arm_imu_to_prism_m[2] = 0.2;
    s.lever_arm_imu_to_poi_m[2] = -1.8;
    s.rts_latency_s = 0.005;
    s.acf.gravity_m_s2 = 9.81;
    s.boot_id = 0xB007u;
    return s;
}

/* run the main loop in 1 ms steps up to t_end_us */
static void run_until(uint64_t t_end_us)
{
    while (rig.now < t_end_us) {
        rig.now += 1000;
        sp_app_step(&app);
    }
}

/* a GSI-8 line through the ISR, one byte per 87 us from t0; returns t0 */
static uint64_t rts_line(const char *text, uint64_t t0)
{
    size_t i, n = strlen(text);
    for (i = 0; i < n; i++) sp_rs232_isr_byte(&app.rs232, (uint8_t)text[i], 0, t0 + 87u * i);
    return t0;
}

static const char LINE[] = "110001+00000001 21.322+10000000 22.322+10000000 31..00+00010000\r\n";

static int find(int type, int from)
{
    int i;
    for (i = from; i < rig.n_msgs; i++)
        if (rig.msgs[i].type == type) return i;
    return -1;
}

SP_TEST(test_init_validates_untouched)
{
    sp_app_settings_t s = settings(), bad;
    sp_app_hal_t h;
    rig_init();
    h = rig_hal();
    memset(&app, 0x77, sizeof app.settings);
    bad = s; bad.imu_period_us = 10;
    SP_CHECK_INT(sp_app_init(&app, &bad, &h), SP_E_ARG);
    bad = s; bad.fusion = 9;
    SP_CHECK_INT(sp_app_init(&app, &bad, &h), SP_E_ARG);
    bad = s; bad.imu.decimation_code = 7;
    SP_CHECK_INT(sp_app_init(&app, &bad, &h), SP_E_ARG);
    bad = s; bad.acf.alpha_base = 2.0;
    SP_CHECK_INT(sp_app_init(&app, &bad, &h), SP_E_ARG);
    SP_CHECK_INT(((unsigned char *)&app)[0], 0x77);
    SP_CHECK_INT(rig.imu.n, 0);
    SP_CHECK_INT(sp_app_init(&app, &s, &h), SP_OK);
}

SP_TEST(test_pole_at_rest_end_to_end)
{
    sp_app_settings_t s = settings();
    sp_app_hal_t h;
    int i, n_poi = 0, n_line = 0, k;
    uint64_t t_lines[40];
    double prism[3];
    rig_init();
    h = rig_hal();
    SP_CHECK_INT(sp_app_init(&app, &s, &h), SP_OK);
    run_until(10000);
    SP_CHECK_INT(rig.first_type, SP_BOARD_MSG_BOARD_INFO);  /* first frame, seq 0 */
    SP_CHECK_INT(rig.first_seq, 0);
    run_until(800000);  /* SCH16T start-up: 250 + 250 + 250 + 5 ms in the driver */
    SP_CHECK_INT(app.imu.state, SP_SCH16T_RUNNING);
    /* one CRC fault on the bus at 3 s: flagged, not fused */
    run_until(3000000);
    rig.imu.corrupt_frame = rig.imu.n + 3;
    run_until(11500000);  /* ACF calibration: 1000 idle samples */
    SP_CHECK(app.fusion.acf.ready);
    for (k = 0; k < 20; k++) { /* 10 Hz, the main loop running in between */
        run_until(11500000u + 100000u * (uint64_t)k);
        t_lines[k] = rts_line(LINE, rig.now + 321u);
    }
    run_until(14000000);
    SP_CHECK_INT(app.diag.imu_errors, 1);
    SP_CHECK_INT(app.fusion.acf.diag.n_ok + 1, app.diag.imu_samples);  /* the bad one kept out */
    SP_CHECK_INT(app.diag.dropped_samples, 0);
    SP_CHECK_INT(rig.n_by_type[SP_BOARD_MSG_IMU_SAMPLE], app.diag.imu_samples);
    SP_CHECK(app.diag.imu_samples >= 1320);  /* 100 Hz from the end of start-up (0.755 s) */
    SP_CHECK_INT(rig.n_by_type[SP_BOARD_MSG_ATTITUDE], rig.n_by_type[SP_BOARD_MSG_IMU_SAMPLE] - 1);
    SP_CHECK_INT(rig.n_by_type[SP_BOARD_MSG_STATUS], 14);  /* at 1, 2, ..., 14 s */
    sp_geo_polar_to_cartesian(10.0, 3.141592653589793 / 2, 3.141592653589793 / 2, prism);
    for (i = 0; i < rig.n_msgs; i++) {
        const sp_board_msg_t *m = &rig.msgs[i];
        if (m->type == SP_BOARD_MSG_RTS_LINE) {
            /* the MCU time of the first byte, not of the last (the LF, 65 bytes later) */
            SP_CHECK(m->u.rts_line.t_start_us == t_lines[n_line]);
            SP_CHECK_INT(m->u.rts_line.line_len, sizeof LINE - 1);
            SP_CHECK(memcmp(m->u.rts_line.line, LINE, sizeof LINE - 1) == 0);
            n_line++;
        } else if (m->type == SP_BOARD_MSG_POI) {
            const sp_board_poi_t *q = &m->u.poi;
            SP_CHECK(q->t_us == t_lines[n_poi] - 5000u);  /* epoch = first byte - latency */
            SP_CHECK_NEAR(q->x_n_raw * 1e-5, prism[0], 1e-5);
            SP_CHECK_NEAR(q->y_n_raw * 1e-5, prism[1], 1e-5);
            SP_CHECK_NEAR(q->z_n_raw * 1e-5, prism[2] - 2.0, 1e-5);  /* POI 2 m below the prism */
            SP_CHECK(q->sigma_x_n_raw == 0xFFFFFFFFu);  /* ACF: no sigma */
            SP_CHECK_INT(q->quality, 2);
            SP_CHECK_INT(q->estimator, 0);
            SP_CHECK(q->flags & 0x01u);  /* RTS_FRESH */
            n_poi++;
        }
    }
    SP_CHECK_INT(n_line, 20);
    SP_CHECK_INT(n_poi, 20);
    SP_CHECK_INT(app.diag.rts_decoded, 20);
}

SP_TEST(test_late_loop_counts_missed_periods)
{
    sp_app_settings_t s = settings();
    sp_app_hal_t h;
    uint32_t before;
    rig_init();
    h = rig_hal();
    sp_app_init(&app, &s, &h);
    run_until(1000000);
    before = app.diag.imu_samples;
    rig.now = app.t_next_sample_us + 25000;  /* the loop stalls: 2.5 periods late */
    sp_app_step(&app);
    SP_CHECK_INT(app.diag.dropped_samples, 2);  /* two slots missed, the third read 5 ms late */
    SP_CHECK_INT(app.diag.imu_samples, before + 1);
    rig.refuse_link = 1;  /* the USB buffer is full: frames dropped, counted, seq advances */
    run_until(1100000);
    SP_CHECK(app.diag.tx_dropped_frames >= 10);
}

static void host_frame(const sp_board_msg_t *m, uint8_t seq)
{
    size_t n;
    sp_board_encode(m, seq, rig.host + rig.host_len, sizeof rig.host - rig.host_len, &n);
    rig.host_len += n;
}

SP_TEST(test_host_commands_acked)
{
    sp_app_settings_t s = settings();
    sp_app_hal_t h;
    sp_board_msg_t m;
    int i, acks = 0, infos = 0;
    rig_init();
    h = rig_hal();
    sp_app_init(&app, &s, &h);
    run_until(20000);
    rig.n_msgs = 0;
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_HELLO;
    m.u.hello.protocol_major = 1;
    host_frame(&m, 0);
    m.type = SP_BOARD_MSG_SET_YAW;
    m.u.set_yaw.yaw_raw = 40000000;  /* > pi */
    host_frame(&m, 1);
    m.type = SP_BOARD_MSG_ACK;  /* a board -> host type sent to the board */
    host_frame(&m, 2);
    run_until(40000);
    for (i = 0; i < rig.n_msgs; i++) {
        if (rig.msgs[i].type == SP_BOARD_MSG_BOARD_INFO) infos++;
        if (rig.msgs[i].type == SP_BOARD_MSG_ACK) {
            const sp_board_ack_t *a = &rig.msgs[i].u.ack;
            SP_CHECK_INT(a->cmd_seq, acks);
            SP_CHECK_INT(a->result, acks == 0 ? 0 : acks == 1 ? 4 : 2);
            acks++;
        }
    }
    SP_CHECK_INT(acks, 3);
    SP_CHECK_INT(infos, 1);
    SP_CHECK(find(SP_BOARD_MSG_BOARD_INFO, 0) < find(SP_BOARD_MSG_ACK, 0));
    SP_CHECK_INT(app.diag.rx_frames, 3);
    SP_CHECK(app.host_seen);
}

/* commands on two links at once: a frame half received on one link is not corrupted by a whole
 * frame on the other (each link has its own decoder); both are answered */
SP_TEST(test_commands_on_two_links)
{
    sp_app_settings_t s = settings();
    sp_app_hal_t h;
    sp_board_msg_t m;
    uint8_t wire[64];
    size_t n, half;
    int i, acks = 0, seen_seq[2] = {-1, -1};
    rig_init();
    h = rig_hal();
    h.link2_read = rig_read2;
    SP_CHECK_INT(sp_app_init(&app, &s, &h), SP_OK);
    run_until(20000);
    rig.n_msgs = 0;
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_HELLO;
    m.u.hello.protocol_major = 1;
    sp_board_encode(&m, 0, wire, sizeof wire, &n);
    half = n / 2;
    memcpy(rig.host, wire, half); /* link 1: the first half of HELLO */
    rig.host_len = half;
    run_until(21000);
    m.type = SP_BOARD_MSG_SET_YAW;
    m.u.set_yaw.yaw_raw = 10000000;
    sp_board_encode(&m, 5, rig.host2, sizeof rig.host2, &rig.host2_len); /* link 2: whole */
    run_until(22000);
    memcpy(rig.host, wire + half, n - half); /* link 1: the rest */
    rig.host_len = n - half;
    run_until(30000);
    for (i = 0; i < rig.n_msgs; i++)
        if (rig.msgs[i].type == SP_BOARD_MSG_ACK) {
            SP_CHECK(acks < 2);
            seen_seq[acks++] = rig.msgs[i].u.ack.cmd_seq;
            SP_CHECK_INT(rig.msgs[i].u.ack.result, 0);
        }
    SP_CHECK_INT(acks, 2);
    SP_CHECK_INT(seen_seq[0], 5); /* SET_YAW (link 2) was complete first */
    SP_CHECK_INT(seen_seq[1], 0);
    SP_CHECK_INT(app.diag.rx_frames, 2);
    SP_CHECK_INT(app.rx.counters.crc_errors + app.rx.counters.cobs_errors, 0);
}

SP_TEST(test_eskf_by_setting_runs)
{
    sp_app_settings_t s = settings();
    sp_app_hal_t h;
    rig_init();
    h = rig_hal();
    s.fusion = SP_APP_FUSION_ESKF;
    SP_CHECK_INT(sp_app_init(&app, &s, &h), SP_OK);
    run_until(3000000);
    rts_line(LINE, 3000000);
    run_until(3200000);
    SP_CHECK_INT(app.diag.fusion_refused, 0);
    SP_CHECK_INT(app.diag.rts_decoded, 1);
    SP_CHECK_INT(app.diag.poi_sent, 0);  /* still calibrating: no POI yet */
    SP_CHECK_INT(rig.n_by_type[SP_BOARD_MSG_BOARD_INFO], 1);
}

static void set_identity_helmert(sp_board_msg_t *m, int64_t tx, int64_t ty, int64_t tz)
{
    int i;
    memset(m, 0, sizeof *m);
    m->type = SP_BOARD_MSG_SET_HELMERT;
    for (i = 0; i < 9; i++) m->u.set_helmert.R_raw[i] = i % 4 == 0 ? 1000000000 : 0;
    m->u.set_helmert.t_raw[0] = tx; m->u.set_helmert.t_raw[1] = ty; m->u.set_helmert.t_raw[2] = tz;
}

/* SET_LEVER_ARMS / SET_HELMERT / SET_FUSION: applied whole between samples before the ACK,
 * refused with their reason and nothing changed, the POI after the ACK on the new settings. */
SP_TEST(test_fusion_settings_commands)
{
    sp_app_settings_t s = settings(), before;
    sp_app_hal_t h;
    sp_board_msg_t m;
    static const uint8_t want[6] = {SP_BOARD_ACK_OK, SP_BOARD_ACK_OK, SP_BOARD_ACK_OK,
                                    SP_BOARD_ACK_NOT_A_ROTATION,
                                    SP_BOARD_ACK_LEVER_ARM_OUT_OF_RANGE, SP_BOARD_ACK_OK};
    int i, acks = 0, last_ack = -1, n_poi = 0;
    double prism[3];
    uint64_t t_line;
    rig_init();
    h = rig_hal();
    SP_CHECK_INT(sp_app_init(&app, &s, &h), SP_OK);
    run_until(11500000); /* ACF calibrated */
    SP_CHECK(app.fusion.acf.ready);
    rig.n_msgs = 0;
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_SET_LEVER_ARMS;
    m.u.set_lever_arms.prism_z_raw = 200000;  /* 0.2 m, as before */
    m.u.set_lever_arms.poi_z_raw = -1000000;  /* -1.0 m (was -1.8) */
    host_frame(&m, 10);
    set_identity_helmert(&m, 10000000, 20000000, 300000); /* t = (100, 200, 3) m */
    host_frame(&m, 11);
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_SET_FUSION;
    m.u.set_fusion.estimator = 0; /* ACF, as running: no restart */
    m.u.set_fusion.rts_latency_us = 7000;
    host_frame(&m, 12);
    run_until(11510000);
    before = app.settings;
    set_identity_helmert(&m, 0, 0, 0);
    m.u.set_helmert.R_raw[8] = -1000000000; /* a reflection */
    host_frame(&m, 13);
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_SET_LEVER_ARMS;
    m.u.set_lever_arms.poi_x_raw = 25000000; /* 25 m */
    host_frame(&m, 14);
    run_until(11520000);
    SP_CHECK(memcmp(&before, &app.settings, sizeof before) == 0); /* refused: nothing changed */
    SP_CHECK_INT(app.diag.settings_applied, 3);
    SP_CHECK_INT(app.diag.settings_refused, 2);
    SP_CHECK_NEAR(app.settings.helmert.t_m[1], 200.0, 1e-9);
    SP_CHECK_NEAR(app.settings.lever_arm_imu_to_poi_m[2], -1.0, 1e-12);
    SP_CHECK_NEAR(app.settings.rts_latency_s, 0.007, 1e-12);
    t_line = rts_line(LINE, rig.now + 100u);
    run_until(11700000);
    sp_geo_polar_to_cartesian(10.0, 3.141592653589793 / 2, 3.141592653589793 / 2, prism);
    for (i = 0; i < rig.n_msgs; i++) {
        const sp_board_msg_t *g = &rig.msgs[i];
        if (g->type == SP_BOARD_MSG_ACK) {
            SP_CHECK_INT(g->u.ack.cmd_seq, 10 + acks);
            SP_CHECK_INT(g->u.ack.result, want[acks]);
            acks++;
            last_ack = i;
        } else if (g->type == SP_BOARD_MSG_POI) {
            SP_CHECK(i > last_ack && acks == 5); /* after the ACKs, on the new settings */
            SP_CHECK(g->u.poi.t_us == t_line - 7000u);
            SP_CHECK_NEAR(g->u.poi.x_n_raw * 1e-5, prism[0] + 100.0, 1e-5);
            SP_CHECK_NEAR(g->u.poi.y_n_raw * 1e-5, prism[1] + 200.0, 1e-5);
            SP_CHECK_NEAR(g->u.poi.z_n_raw * 1e-5, prism[2] + 3.0 - 1.2, 1e-5);
            n_poi++;
        }
    }
    SP_CHECK_INT(acks, 5);
    SP_CHECK_INT(n_poi, 1);
    /* another estimator: the fusion starts again from its calibration */
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_SET_FUSION;
    m.u.set_fusion.estimator = 1;
    m.u.set_fusion.mode = 2; /* free */
    host_frame(&m, 15);
    rig.n_msgs = 0;
    run_until(11720000);
    SP_CHECK_INT(app.settings.fusion, SP_APP_FUSION_ESKF);
    SP_CHECK_INT(app.settings.eskf.mode, SP_ESKF_MODE_FREE);
    SP_CHECK(!sp_eskf_initialised(&app.fusion.eskf));
    SP_CHECK_INT(find(SP_BOARD_MSG_ACK, 0) >= 0 ? rig.msgs[find(SP_BOARD_MSG_ACK, 0)].u.ack.result : -1,
                 want[5]);
    SP_CHECK_INT(app.diag.settings_applied, 4);
}

/* GeoCOM replies (TMC_GetSimpleMea) decoded and fused on the MCU like GSI polar lines; a bad
 * one is counted by its sp_geocom reason, not as an unknown format */
SP_TEST(test_geocom_lines_decoded)
{
    sp_app_settings_t s = settings();
    sp_app_hal_t h;
    int k, n_poi = 0;
    double prism[3];
    rig_init();
    h = rig_hal();
    SP_CHECK_INT(sp_app_init(&app, &s, &h), SP_OK);
    run_until(11500000);  /* ACF calibration */
    SP_CHECK(app.fusion.acf.ready);
    rts_line("%R1P,0,0:0,1.5707963267948966,1.5707963267948966,10.0\r\n", rig.now + 100u);
    run_until(11600000);
    rts_line("%R1P,0,1,11262:0,1.0,1.5,20.009\r\n", rig.now + 100u);  /* CRC 11263 */
    rts_line("%R1P,0,0:8710,1.0,1.5,20.0\r\n", rig.now + 20000u);     /* AUT_NO_TARGET */
    run_until(11700000);
    SP_CHECK_INT(app.diag.rts_lines, 3);
    SP_CHECK_INT(app.diag.rts_decoded, 1);
    SP_CHECK_INT(app.diag.rts_geocom_rejected[SP_GEOCOM_CHECKSUM], 1);
    SP_CHECK_INT(app.diag.rts_geocom_rejected[SP_GEOCOM_RETURN_CODE], 1);
    SP_CHECK_INT(app.diag.rts_rejected[0], 0);
    sp_geo_polar_to_cartesian(10.0, 3.141592653589793 / 2, 3.141592653589793 / 2, prism);
    for (k = 0; k < rig.n_msgs; k++) {
        const sp_board_msg_t *m = &rig.msgs[k];
        if (m->type != SP_BOARD_MSG_POI) continue;
        SP_CHECK_NEAR(m->u.poi.x_n_raw * 1e-5, prism[0], 1e-5);
        SP_CHECK_NEAR(m->u.poi.y_n_raw * 1e-5, prism[1], 1e-5);
        SP_CHECK_NEAR(m->u.poi.z_n_raw * 1e-5, prism[2] - 2.0, 1e-5);
        n_poi++;
    }
    SP_CHECK_INT(n_poi, 1);
    s.geocom_rpc = 2109;  /* not a decoded RPC: refused, nothing touched */
    SP_CHECK_INT(sp_app_init(&app, &s, &h), SP_E_ARG);
}

SP_TEST_MAIN("test_app", SP_CASE(test_fusion_settings_commands), SP_CASE(test_init_validates_untouched), SP_CASE(test_pole_at_rest_end_to_end),
             SP_CASE(test_late_loop_counts_missed_periods), SP_CASE(test_host_commands_acked),
             SP_CASE(test_eskf_by_setting_runs), SP_CASE(test_commands_on_two_links),
             SP_CASE(test_geocom_lines_decoded))
