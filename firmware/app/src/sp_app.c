/* sp_app.c - the board's main loop: sample, check, filter, forward (see sp_app.h). */
#include "sp_app.h"

#include <math.h>
#include <string.h>

#include "sp_rotation.h"

/* IMU_SAMPLE.status bits (docs/serial_protocol.md 3.2) */
#define IMU_SENSOR_FAIL 0x001u
#define IMU_SPI_CRC_ERROR 0x002u
#define IMU_GYRO_SATURATED 0x004u
#define IMU_ACCEL_SATURATED 0x008u
#define IMU_GYRO_STATUS_FAIL 0x010u
#define IMU_ACCEL_STATUS_FAIL 0x020u
#define IMU_TEMP_STATUS_FAIL 0x040u
#define IMU_BIAS_CORRECTED 0x100u
#define IMU_CALIBRATING 0x200u
#define IMU_INVALID 0x03Fu
/* ATTITUDE.status bits (3.3) */
#define ATT_VALID 0x01u
#define ATT_GYRO_BIAS_VALID 0x02u
#define ATT_ACCEL_REJECTED 0x04u
#define ATT_IMU_FAULT 0x08u
#define ATT_CALIBRATING 0x10u
#define ATT_YAW_SET 0x20u
/* STATUS.flags (3.5) */
#define ST_IMU_OK 0x01u
#define ST_CALIBRATING 0x02u
#define ST_GYRO_BIAS_VALID 0x04u
#define ST_RTS_ACTIVE 0x08u
#define ST_HOST_SEEN 0x20u
/* POI (3.8) */
#define POI_NO_SOLUTION 0
#define POI_CONVERGING 1
#define POI_FLOAT 2
#define POI_FIXED 3
#define POI_RTS_FRESH 0x01u
#define POI_IMU_FAULT 0x02u
#define POI_RTS_REJECTED 0x04u
#define POI_HEADING_VALID 0x08u
#define POI_CALIBRATING 0x10u
#define POI_PROPAGATED 0x20u
#define FIXED_SIGMA_H_M 0.02 /* docs/pgns.md: 129029 RTK fixed */
/* ACK results (3.6) */
#define ACK_OK 0
#define ACK_ACCEPTED 1
#define ACK_UNKNOWN_COMMAND 2
#define ACK_INVALID_ARGUMENT 4
#define ACK_BUSY 5
#define ACK_UNSUPPORTED_VERSION 6

#define PI 3.141592653589793
#define TWO_PI 6.283185307179586

static int64_t quantise(double v, double lsb) { return (int64_t)llround(v / lsb); }

void sp_app_default_settings(sp_app_settings_t *s)
{
    memset(s, 0, sizeof *s);
    s->imu_period_us = 10000;
    s->status_period_us = 1000000;
    s->fusion = SP_APP_FUSION_ACF;
    s->rts_latency_s = 0.0;
    s->rts_stale_us = 500000;
    sp_helmert_identity(&s->helmert);
    sp_sch16t_default_settings(&s->imu);
    sp_acf_default_settings(&s->acf);
    sp_eskf_default_settings(&s->eskf);
    sp_gsi_default_settings(&s->gsi);
    s->rts_baud = 115200;
    sp_geocom_default_settings(&s->geocom);
    s->geocom_rpc = SP_GEOCOM_GET_SIMPLE_MEA;
}

static int finite3(const double *v) { return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]); }

sp_status_t sp_app_init(sp_app_t *app, const sp_app_settings_t *s, const sp_app_hal_t *hal)
{
    sp_acf_t probe_acf;
    sp_sch16t_t probe_imu;
    uint64_t now;
    if (app == NULL || s == NULL || hal == NULL || hal->now_us == NULL || hal->link_write == NULL ||
        hal->spi.transfer == NULL)
        return SP_E_ARG;
    if (s->imu_period_us < 1000 || s->status_period_us < s->imu_period_us ||
        s->fusion < SP_APP_FUSION_NONE || s->fusion > SP_APP_FUSION_ESKF ||
        !(s->rts_latency_s >= 0.0 && s->rts_latency_s < 1.0) || s->rts_baud == 0 ||
        !(s->gsi.max_distance_m > 0.0) || !(s->geocom.max_distance_m > 0.0) ||
        (s->geocom_rpc != SP_GEOCOM_GET_SIMPLE_MEA && s->geocom_rpc != SP_GEOCOM_GET_COORDINATE) ||
        !finite3(s->lever_arm_imu_to_prism_m) ||
        !finite3(s->lever_arm_imu_to_poi_m) || !(s->helmert.scale > 0.0))
        return SP_E_ARG;
    now = hal->now_us(hal->ctx);
    if (sp_sch16t_init(&probe_imu, &s->imu, hal->spi, now) != SP_OK ||
        sp_acf_init(&probe_acf, &s->acf) != SP_OK || sp_eskf_check_settings(&s->eskf) != SP_OK)
        return SP_E_ARG; /* nothing touched: configuration is never half-applied */
    memset(app, 0, sizeof *app);
    app->settings = *s;
    app->hal = *hal;
    app->imu = probe_imu;
    sp_rs232_init(&app->rs232);
    if (s->fusion == SP_APP_FUSION_ESKF) {
        if (sp_eskf_init(&app->fusion.eskf, &s->eskf, s->lever_arm_imu_to_prism_m,
                         s->lever_arm_imu_to_poi_m) != SP_OK)
            return SP_E_ARG;
    } else {
        app->fusion.acf = probe_acf;
    }
    sp_board_decoder_init(&app->rx);
    sp_board_decoder_init(&app->rx2);
    app->t_next_sample_us = now;
    app->t_next_status_us = now + s->status_period_us;
    return SP_OK;
}

/* ---- board link out ------------------------------------------------------------------------ */
static void send(sp_app_t *app, sp_board_msg_t *m)
{
    uint8_t wire[SP_BOARD_MAX_WIRE_FRAME];
    size_t n;
    uint8_t seq = app->tx_seq++; /* counted whether or not the link takes it (3.5) */
    if (sp_board_encode(m, seq, wire, sizeof wire, &n) != SP_OK) return;
    if (app->hal.link_write(app->hal.ctx, wire, n)) {
        app->diag.tx_frames++;
    } else {
        app->diag.tx_dropped_frames++;
    }
}

static void send_board_info(sp_app_t *app)
{
    sp_board_msg_t m;
    sp_board_info_t *b = &m.u.board_info;
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_BOARD_INFO;
    b->protocol_major = 1;
    b->protocol_minor = SP_BOARD_PROTOCOL_MINOR; /* POI (1.1) and the fusion settings (1.2) */
    b->fw_major = SP_APP_FW_MAJOR;
    b->fw_minor = SP_APP_FW_MINOR;
    b->fw_patch = SP_APP_FW_PATCH;
    memcpy(b->board_uid, app->settings.board_uid, SP_BOARD_UID_SIZE);
    b->imu_type = 1;
    b->imu_rate_raw = (uint16_t)(100000000u / app->settings.imu_period_us);
    b->attitude_rate_raw = app->settings.fusion == SP_APP_FUSION_NONE ? 0 : b->imu_rate_raw;
    b->status_period_ms = (uint16_t)(app->settings.status_period_us / 1000u);
    b->rts_baud = app->settings.rts_baud;
    b->boot_id = app->settings.boot_id;
    send(app, &m);
}

static void send_ack(sp_app_t *app, uint8_t type, uint8_t seq, uint8_t result)
{
    sp_board_msg_t m;
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_ACK;
    m.u.ack.cmd_type = type;
    m.u.ack.cmd_seq = seq;
    m.u.ack.result = result;
    send(app, &m);
}

/* ---- fusion state queries ---------------------------------------------------------------- */
static int fusion_ready(const sp_app_t *app)
{
    if (app->settings.fusion == SP_APP_FUSION_ACF) return app->fusion.acf.ready != 0;
    if (app->settings.fusion == SP_APP_FUSION_ESKF) return sp_eskf_initialised(&app->fusion.eskf) != 0;
    return 0;
}

static int calibrating(const sp_app_t *app)
{
    if (app->settings.fusion == SP_APP_FUSION_ACF) return !app->fusion.acf.calibrated;
    if (app->settings.fusion == SP_APP_FUSION_ESKF) return !sp_eskf_initialised(&app->fusion.eskf);
    return 0;
}

static int attitude(const sp_app_t *app, double rpy[3])
{
    if (app->settings.fusion == SP_APP_FUSION_ACF) return sp_acf_attitude(&app->fusion.acf, rpy) == SP_OK;
    if (app->settings.fusion == SP_APP_FUSION_ESKF)
        return sp_eskf_attitude_rad(&app->fusion.eskf, rpy) == SP_OK;
    return 0;
}

/* ---- sample, check, filter ---------------------------------------------------------------- */
static uint16_t imu_status_bits(const sp_sch16t_sample_t *s)
{
    uint16_t st = 0;
    int i;
    for (i = 0; i < 7; i++) {
        uint32_t f = s->channel_flags[i];
        if (f & (SP_SCH16T_FLAG_CRC | SP_SCH16T_FLAG_NO_RESPONSE | SP_SCH16T_FLAG_ADDRESS))
            st |= IMU_SPI_CRC_ERROR;
        if (f & (SP_SCH16T_FLAG_IDS | SP_SCH16T_FLAG_INIT)) st |= IMU_SENSOR_FAIL;
        if (f & (SP_SCH16T_FLAG_STATUS | SP_SCH16T_FLAG_CE))
            st |= i < 3 ? IMU_GYRO_STATUS_FAIL : i < 6 ? IMU_ACCEL_STATUS_FAIL : IMU_TEMP_STATUS_FAIL;
        if (f & SP_SCH16T_FLAG_SATURATED) {
            if (i < 3) st |= IMU_GYRO_SATURATED;
            else if (i < 6) st |= IMU_ACCEL_SATURATED;
            else st |= IMU_TEMP_STATUS_FAIL;
        }
    }
    if (s->flags & SP_SCH16T_FLAG_NOT_RUNNING) st |= IMU_SENSOR_FAIL;
    return st;
}

static void task_sample(sp_app_t *app, uint64_t now)
{
    sp_sch16t_sample_t s;
    sp_board_msg_t m;
    uint16_t st;
    int i;
    double t_s;
    const uint32_t period = app->settings.imu_period_us;
    if (now < app->t_next_sample_us) return;
    if (app->imu.state != SP_SCH16T_RUNNING) { /* start-up: no sample slots to miss yet */
        sp_sch16t_startup_step(&app->imu, now);
        app->t_next_sample_us = now + period;
        return;
    }
    if (now >= app->t_next_sample_us + period) { /* periods missed: count, re-align */
        uint64_t missed = (now - app->t_next_sample_us) / period;
        app->diag.dropped_samples += (uint32_t)missed;
        app->t_next_sample_us += missed * period;
    }
    app->t_next_sample_us += period;
    (void)sp_sch16t_read_sample(&app->imu, &s);
    app->diag.imu_samples++;
    app->t_last_sample_us = now;
    st = imu_status_bits(&s); /* check */
    if (calibrating(app)) st |= IMU_CALIBRATING;
    if (st & IMU_INVALID) app->diag.imu_errors++;
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_IMU_SAMPLE;
    m.u.imu_sample.t_us = now;
    for (i = 0; i < 3; i++) {
        m.u.imu_sample.gyro_raw[i] = (int32_t)quantise(s.rate_rad_s[i], 1e-7);
        m.u.imu_sample.accel_raw[i] = (int32_t)quantise(s.accel_m_s2[i], 1e-6);
    }
    m.u.imu_sample.temp_raw = (int16_t)s.raw[6];
    m.u.imu_sample.status = st;
    send(app, &m);
    app->imu_fault = (st & IMU_INVALID) != 0;
    if (app->imu_fault || app->settings.fusion == SP_APP_FUSION_NONE) return;
    /* filter: body = sensor axes (docs/serial_protocol.md 6: identity mount) */
    t_s = (double)now * 1e-6;
    {
        sp_status_t fst = app->settings.fusion == SP_APP_FUSION_ACF
                              ? sp_acf_update(&app->fusion.acf, t_s, s.rate_rad_s, s.accel_m_s2)
                              : sp_eskf_update_imu(&app->fusion.eskf, t_s, s.rate_rad_s, s.accel_m_s2);
        if (fst == SP_E_NAN || fst == SP_E_TIME_BACKWARDS || fst == SP_E_SATURATED ||
            fst == SP_E_ARG)
            app->diag.fusion_refused++;
    }
    if (app->calibration_pending && !calibrating(app)) {
        app->calibration_pending = 0;
        send_ack(app, SP_BOARD_MSG_START_CALIBRATION, app->calibration_seq, ACK_OK);
    }
    {
        double rpy[3];
        uint16_t ast = 0;
        memset(&m, 0, sizeof m);
        m.type = SP_BOARD_MSG_ATTITUDE;
        m.u.attitude.t_us = now;
        if (attitude(app, rpy)) {
            ast |= ATT_VALID | ATT_GYRO_BIAS_VALID;
            m.u.attitude.roll_raw = (int32_t)quantise(rpy[0], 1e-7);
            m.u.attitude.pitch_raw = (int32_t)quantise(rpy[1], 1e-7);
            m.u.attitude.yaw_raw = (int32_t)quantise(rpy[2], 1e-7);
        }
        if (app->settings.fusion == SP_APP_FUSION_ACF && app->fusion.acf.diag.has_update) {
            m.u.attitude.alpha_dyn_raw = (uint16_t)quantise(app->fusion.acf.diag.alpha_dyn, 1e-4);
            if (app->fusion.acf.diag.alpha_dyn >= 1.0) ast |= ATT_ACCEL_REJECTED;
        }
        if (calibrating(app)) ast |= ATT_CALIBRATING;
        if (app->yaw_set) ast |= ATT_YAW_SET;
        m.u.attitude.status = ast;
        send(app, &m);
    }
}

/* ---- POI ------------------------------------------------------------------------------- */
/* 1-sigma per axis of the ESKF POI: RTS noise through polar -> N, plus the attitude covariance
 * through the rotated prism -> POI lever (as fusion/online.py poi_sigma_h_m, per axis). */
static void eskf_sigma(sp_app_t *app, double D, double Hz, double V, double sigma[3])
{
    const sp_eskf_t *f = &app->fusion.eskf;
    const sp_helmert_t *h = &app->settings.helmert;
    const sp_eskf_rts_noise_t *nz = &app->settings.eskf.rts_noise;
    double x[SP_ESKF_NX], R[9], lb[3], ln[3], J[9], Crts[9], C[9], S[9], A[9];
    double var[3], p0[3], p1[3], steps[3] = {1e-3, 1e-6, 1e-6};
    double sd = nz->distance_sigma_m + nz->distance_sigma_ppm * 1e-6 * D;
    int i, j, k, n = f->n;
    var[0] = sd * sd;
    var[1] = var[2] = nz->angle_sigma_rad * nz->angle_sigma_rad;
    for (k = 0; k < 3; k++) { /* Jacobian of polar -> RTS by central differences */
        double a[3] = {D, Hz, V}, b[3] = {D, Hz, V};
        a[k] += steps[k];
        b[k] -= steps[k];
        sp_geo_polar_to_cartesian(a[0], a[1], a[2], p0);
        sp_geo_polar_to_cartesian(b[0], b[1], b[2], p1);
        for (i = 0; i < 3; i++) J[3 * i + k] = (p0[i] - p1[i]) / (2.0 * steps[k]);
    }
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++) {
            double acc = 0.0;
            for (k = 0; k < 3; k++) acc += J[3 * i + k] * var[k] * J[3 * j + k];
            Crts[3 * i + j] = acc;
        }
    for (i = 0; i < 3; i++) /* C = s^2 R Crts R^T */
        for (j = 0; j < 3; j++) {
            double acc = 0.0;
            int a, b;
            for (a = 0; a < 3; a++)
                for (b = 0; b < 3; b++) acc += h->R[3 * i + a] * Crts[3 * a + b] * h->R[3 * j + b];
            C[3 * i + j] = h->scale * h->scale * acc;
        }
    sp_eskf_state(f, x, app->P);
    sp_rot_quat_to_R(x, R);
    sp_geo_lever_arm_prism_to_poi(app->settings.lever_arm_imu_to_prism_m,
                                  app->settings.lever_arm_imu_to_poi_m, lb);
    for (i = 0; i < 3; i++) ln[i] = R[3 * i] * lb[0] + R[3 * i + 1] * lb[1] + R[3 * i + 2] * lb[2];
    S[0] = 0; S[1] = -ln[2]; S[2] = ln[1];
    S[3] = ln[2]; S[4] = 0; S[5] = -ln[0];
    S[6] = -ln[1]; S[7] = ln[0]; S[8] = 0;
    for (i = 0; i < 3; i++) /* A = S P_thth */
        for (j = 0; j < 3; j++) {
            double acc = 0.0;
            for (k = 0; k < 3; k++) acc += S[3 * i + k] * app->P[n * k + j];
            A[3 * i + j] = acc;
        }
    for (i = 0; i < 3; i++) {
        double att = 0.0;
        for (k = 0; k < 3; k++) att += A[3 * i + k] * S[3 * i + k];
        sigma[i] = sqrt(fmax(C[4 * i] + att, 0.0));
    }
}

static uint32_t sigma_raw(double s)
{
    double r = s / 1e-5;
    if (!(r >= 0.0)) return 0xFFFFFFFFu;
    return r >= 4294967294.0 ? 0xFFFFFFFEu : (uint32_t)llround(r);
}

static void send_poi(sp_app_t *app, uint64_t t_us, const double poi[3], const double *sigma,
                     const double rpy[3], int quality, uint16_t flags)
{
    sp_board_msg_t m;
    sp_board_poi_t *q = &m.u.poi;
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_POI;
    q->t_us = t_us;
    q->x_n_raw = quantise(poi[0], 1e-5);
    q->y_n_raw = quantise(poi[1], 1e-5);
    q->z_n_raw = quantise(poi[2], 1e-5);
    q->sigma_x_n_raw = sigma ? sigma_raw(sigma[0]) : 0xFFFFFFFFu;
    q->sigma_y_n_raw = sigma ? sigma_raw(sigma[1]) : 0xFFFFFFFFu;
    q->sigma_z_n_raw = sigma ? sigma_raw(sigma[2]) : 0xFFFFFFFFu;
    q->roll_raw = (int32_t)quantise(rpy[0], 1e-7);
    q->pitch_raw = (int32_t)quantise(rpy[1], 1e-7);
    q->yaw_raw = (int32_t)quantise(rpy[2], 1e-7);
    q->rts_age_us = t_us >= app->t_last_rts_epoch_us
                        ? (uint32_t)(t_us - app->t_last_rts_epoch_us > 0xFFFFFFFEull
                                         ? 0xFFFFFFFEull : t_us - app->t_last_rts_epoch_us)
                        : 0;
    q->quality = (uint8_t)quality;
    q->estimator = app->settings.fusion == SP_APP_FUSION_ESKF ? 1 : 0;
    if (q->rts_age_us < app->settings.rts_stale_us) flags |= POI_RTS_FRESH;
    if (app->imu_fault) flags |= POI_IMU_FAULT;
    if (calibrating(app)) flags |= POI_CALIBRATING;
    q->flags = flags;
    send(app, &m);
    app->diag.poi_sent++;
}

/* One decoded polar observation (face I) with its epoch: into the fusion, then a POI. */
static void fuse_rts(sp_app_t *app, uint64_t t_epoch_us, uint64_t t_arrival_us, double D,
                     double Hz, double V)
{
    double rpy[3], prism[3], poi[3];
    const sp_app_settings_t *s = &app->settings;
    app->t_last_rts_epoch_us = t_epoch_us;
    app->has_rts = 1;
    if (s->fusion == SP_APP_FUSION_ACF) {
        if (!attitude(app, rpy)) return;
        if (sp_geo_poi_from_rts(&s->helmert, D, Hz, V, rpy, s->lever_arm_imu_to_prism_m,
                                s->lever_arm_imu_to_poi_m, prism, poi) != SP_OK)
            return;
        app->diag.rts_fused++;
        /* the ACF has no covariance: FLOAT at best (never FIXED without a sigma) */
        send_poi(app, t_epoch_us, poi, NULL, rpy, POI_FLOAT, POI_HEADING_VALID);
    } else if (s->fusion == SP_APP_FUSION_ESKF) {
        sp_status_t st = sp_eskf_update_rts(&app->fusion.eskf, (double)t_epoch_us * 1e-6,
                                            (double)t_arrival_us * 1e-6, D, Hz, V,
                                            s->helmert.scale, s->helmert.R, s->helmert.t_m,
                                            1 /* first byte's MCU time - latency */);
        double sigma[3];
        int quality;
        app->rts_rejected_last = st == SP_E_REJECTED;
        if (st == SP_OK) app->diag.rts_fused++;
        if (!sp_eskf_initialised(&app->fusion.eskf) || sp_eskf_poi_n_m(&app->fusion.eskf, poi) != SP_OK ||
            sp_eskf_attitude_rad(&app->fusion.eskf, rpy) != SP_OK)
            return;
        eskf_sigma(app, D, Hz, V, sigma);
        quality = !sp_eskf_ready(&app->fusion.eskf)           ? POI_CONVERGING
                  : hypot(sigma[0], sigma[1]) <= FIXED_SIGMA_H_M ? POI_FIXED
                                                                 : POI_FLOAT;
        send_poi(app, app->t_last_sample_us, poi, sigma, rpy, quality,
                 (uint16_t)((app->rts_rejected_last ? POI_RTS_REJECTED : 0) | POI_PROPAGATED |
                            (sp_eskf_ready(&app->fusion.eskf) ? POI_HEADING_VALID : 0)));
    }
}

/* ---- forward ------------------------------------------------------------------------------ */
/* a polar RTS epoch decoded on the MCU into the fusion (face II as face I, as rts_lines) */
static void fuse_polar(sp_app_t *app, uint64_t t_first_us, double D, double Hz, double V)
{
    uint64_t latency_us = (uint64_t)llround(app->settings.rts_latency_s * 1e6);
    if (app->settings.fusion == SP_APP_FUSION_NONE) return;
    if (V > PI) {
        V = TWO_PI - V;
        Hz = fmod(Hz + PI, TWO_PI);
    }
    fuse_rts(app, t_first_us > latency_us ? t_first_us - latency_us : 0, t_first_us, D, Hz, V);
}

static void forward_line(sp_app_t *app, const char *line, size_t len, uint64_t t_first_us)
{
    sp_board_msg_t m;
    sp_gsi_obs_t obs;
    sp_gsi_reason_t r;
    size_t off = 0, i;
    int ascii = 1;
    /* RTS_LINE: raw bytes + CR LF (the capture normalises the terminator), 256 per frame */
    while (off < len + 2) {
        size_t n = len + 2 - off > SP_BOARD_MAX_RTS_LINE ? SP_BOARD_MAX_RTS_LINE : len + 2 - off;
        memset(&m, 0, sizeof m);
        m.type = SP_BOARD_MSG_RTS_LINE;
        m.u.rts_line.t_start_us = t_first_us;
        m.u.rts_line.duration_us = (uint32_t)(((uint64_t)(len + 1) * 10u * 1000000u) /
                                              app->settings.rts_baud);
        m.u.rts_line.flags = off + n < len + 2 ? 0x04 : 0; /* TRUNCATED */
        for (i = 0; i < n; i++) {
            size_t k = off + i;
            m.u.rts_line.line[i] = (uint8_t)(k < len ? line[k] : k == len ? '\r' : '\n');
        }
        m.u.rts_line.line_len = (uint16_t)n;
        send(app, &m);
        off += n;
    }
    app->diag.rts_lines++;
    app->t_last_line_us = t_first_us;
    /* decode on the MCU (the host's rts_lines rules: ASCII, "%R1P" GeoCOM, GSI by its first
     * character) */
    for (i = 0; i < len; i++)
        if ((unsigned char)line[i] > 0x7Fu) ascii = 0;
    if (ascii && len >= 4 && memcmp(line, "%R1P", 4) == 0) {
        sp_geocom_obs_t g;
        sp_geocom_reason_t gr = sp_geocom_decode(line, len, app->settings.geocom_rpc,
                                                 &app->settings.geocom, &g);
        if (gr != SP_GEOCOM_OK) {
            app->diag.rts_geocom_rejected[gr < 8 ? gr : 0]++;
            return;
        }
        app->diag.rts_decoded++;
        if (g.rpc == SP_GEOCOM_GET_SIMPLE_MEA)
            fuse_polar(app, t_first_us, g.slope_distance_m, g.Hz_rad, g.V_rad);
        return;
    }
    if (!ascii || len == 0 || !(line[0] == '*' || (line[0] >= '0' && line[0] <= '9'))) {
        app->diag.rts_rejected[0]++; /* non-ASCII or unknown format */
        return;
    }
    r = sp_gsi_decode_block(line, len, &app->settings.gsi, &obs);
    if (r != SP_GSI_OK) {
        app->diag.rts_rejected[r < 10 ? r : 0]++;
        return;
    }
    app->diag.rts_decoded++;
    if (obs.kind == SP_GSI_POLAR)
        fuse_polar(app, t_first_us, obs.slope_distance_m, obs.Hz_rad, obs.V_rad);
}

static void task_forward(sp_app_t *app)
{
    const char *line;
    size_t len;
    uint64_t t;
    while (sp_rs232_next_line(&app->rs232, &line, &len, &t)) forward_line(app, line, len, t);
    app->diag.rts_errors = app->rs232.diag.lines_lost;
}

/* ---- fusion settings commands (docs/serial_protocol.md 3.9) --------------------------------- */
/* They run from task_commands, i.e. between two IMU samples, and change everything or nothing
 * before the ACK is queued: every POI after the ACK uses the new settings. */
static int same3(const double *a, const double *b) { return a[0] == b[0] && a[1] == b[1] && a[2] == b[2]; }

/* New lever arms or Helmert for a running fusion: the ESKF searches its heading again with
 * them (calibration and tilt kept); the ACF reads them from the settings at its next epoch. */
static uint8_t restart_geometry(sp_app_t *app, const double prism[3], const double poi[3])
{
    if (app->settings.fusion == SP_APP_FUSION_ESKF &&
        sp_eskf_restart(&app->fusion.eskf, prism, poi) != SP_OK)
        return SP_BOARD_ACK_FAILED; /* only for non-finite arms, which the codec cannot carry */
    return SP_BOARD_ACK_OK;
}

static uint8_t set_lever_arms(sp_app_t *app, const sp_board_set_lever_arms_t *l)
{
    double prism[3], poi[3];
    uint8_t r;
    prism[0] = l->prism_x_raw * 1e-6; prism[1] = l->prism_y_raw * 1e-6; prism[2] = l->prism_z_raw * 1e-6;
    poi[0] = l->poi_x_raw * 1e-6; poi[1] = l->poi_y_raw * 1e-6; poi[2] = l->poi_z_raw * 1e-6;
    if (same3(prism, app->settings.lever_arm_imu_to_prism_m) &&
        same3(poi, app->settings.lever_arm_imu_to_poi_m))
        return SP_BOARD_ACK_OK; /* idempotent: a repeat does not restart the heading search */
    r = restart_geometry(app, prism, poi);
    if (r != SP_BOARD_ACK_OK) return r;
    memcpy(app->settings.lever_arm_imu_to_prism_m, prism, sizeof prism);
    memcpy(app->settings.lever_arm_imu_to_poi_m, poi, sizeof poi);
    return SP_BOARD_ACK_OK;
}

static uint8_t set_helmert(sp_app_t *app, const sp_board_set_helmert_t *c)
{
    sp_helmert_t h;
    int i;
    uint8_t r;
    h.scale = 1.0 + c->scale_ppb * 1e-9;
    for (i = 0; i < 9; i++) h.R[i] = c->R_raw[i] * 1e-9;
    for (i = 0; i < 3; i++) h.t_m[i] = (double)c->t_raw[i] * 1e-5;
    if (memcmp(&h, &app->settings.helmert, sizeof h) == 0) return SP_BOARD_ACK_OK;
    r = restart_geometry(app, app->settings.lever_arm_imu_to_prism_m,
                         app->settings.lever_arm_imu_to_poi_m); /* POI states live in N */
    if (r != SP_BOARD_ACK_OK) return r;
    app->settings.helmert = h;
    return SP_BOARD_ACK_OK;
}

static uint8_t set_fusion(sp_app_t *app, const sp_board_set_fusion_t *c)
{
    int32_t fusion = c->estimator == 0 ? SP_APP_FUSION_ACF : SP_APP_FUSION_ESKF;
    sp_app_settings_t *s = &app->settings;
    if (fusion != s->fusion || (fusion == SP_APP_FUSION_ESKF && (int32_t)c->mode != s->eskf.mode)) {
        if (fusion == SP_APP_FUSION_ESKF) {
            sp_eskf_settings_t e = s->eskf;
            e.mode = c->mode;
            if (sp_eskf_check_settings(&e) != SP_OK) return SP_BOARD_ACK_FAILED; /* untouched */
            /* checked above, so the in-place start cannot fail half way */
            if (sp_eskf_init(&app->fusion.eskf, &e, s->lever_arm_imu_to_prism_m,
                             s->lever_arm_imu_to_poi_m) != SP_OK)
                return SP_BOARD_ACK_FAILED;
            s->eskf = e;
        } else {
            sp_acf_t acf;
            if (sp_acf_init(&acf, &s->acf) != SP_OK) return SP_BOARD_ACK_FAILED;
            app->fusion.acf = acf;
        }
        s->fusion = fusion;
        app->yaw_set = 0;
        app->imu_fault = 0;
        app->rts_rejected_last = 0;
        app->calibration_pending = 0; /* a running ACF calibration went with its filter */
    }
    s->rts_latency_s = c->rts_latency_us * 1e-6;
    return SP_BOARD_ACK_OK;
}

/* ---- host commands ------------------------------------------------------------------------ */
static void handle(sp_app_t *app, const sp_board_msg_t *m)
{
    uint8_t result = ACK_OK;
    app->diag.rx_frames++;
    switch (m->type) {
    case SP_BOARD_MSG_HELLO:
        if (m->u.hello.protocol_major != 1) {
            result = ACK_UNSUPPORTED_VERSION;
        } else {
            app->host_seen = 1;
            send_board_info(app);
        }
        break;
    case SP_BOARD_MSG_SET_YAW: {
        double yaw = (double)m->u.set_yaw.yaw_raw * 1e-7;
        if (m->u.set_yaw.yaw_raw > 31415927 || m->u.set_yaw.yaw_raw < -31415927) {
            result = ACK_INVALID_ARGUMENT;
        } else if (app->settings.fusion == SP_APP_FUSION_ACF) {
            result = sp_acf_reset_yaw(&app->fusion.acf, yaw) == SP_OK ? ACK_OK : ACK_INVALID_ARGUMENT;
        } else if (app->settings.fusion == SP_APP_FUSION_ESKF) {
            result = sp_eskf_reset_yaw(&app->fusion.eskf, yaw) == SP_OK ? ACK_OK : 7 /* FAILED */;
        }
        if (result == ACK_OK) app->yaw_set = 1;
        break;
    }
    case SP_BOARD_MSG_SET_FILTER: {
        const sp_board_set_filter_t *f = &m->u.set_filter;
        if (f->alpha_base_raw > 10000 || f->delta_a_threshold_raw == 0 || (f->flags & ~1u)) {
            result = ACK_INVALID_ARGUMENT;
        } else if (app->settings.fusion == SP_APP_FUSION_ACF) {
            /* both constants at once (never half-applied); flash persistence: not implemented */
            app->fusion.acf.settings.alpha_base = f->alpha_base_raw * 1e-4;
            app->fusion.acf.settings.delta_a_threshold_m_s2 = f->delta_a_threshold_raw * 1e-3;
        }
        break;
    }
    case SP_BOARD_MSG_START_CALIBRATION:
        if (m->u.start_calibration.kind != 0) {
            result = ACK_INVALID_ARGUMENT;
        } else if (app->calibration_pending) {
            result = ACK_BUSY;
        } else if (app->settings.fusion == SP_APP_FUSION_ACF) {
            sp_acf_restart_calibration(&app->fusion.acf);
            app->calibration_pending = 1;
            app->calibration_seq = m->seq;
            result = ACK_ACCEPTED;
        } else {
            result = 7; /* FAILED: the ESKF calibrates once at its start */
        }
        break;
    case SP_BOARD_MSG_SET_LEVER_ARMS:
    case SP_BOARD_MSG_SET_HELMERT:
    case SP_BOARD_MSG_SET_FUSION:
        result = sp_board_command_refusal(m); /* the whole payload checked first */
        if (result == SP_BOARD_ACK_OK)
            result = m->type == SP_BOARD_MSG_SET_LEVER_ARMS ? set_lever_arms(app, &m->u.set_lever_arms)
                     : m->type == SP_BOARD_MSG_SET_HELMERT ? set_helmert(app, &m->u.set_helmert)
                                                           : set_fusion(app, &m->u.set_fusion);
        if (result == SP_BOARD_ACK_OK) app->diag.settings_applied++;
        else app->diag.settings_refused++;
        break;
    default:
        result = ACK_UNKNOWN_COMMAND;
        break;
    }
    send_ack(app, m->type, m->seq, result);
}

static void read_link(sp_app_t *app, size_t (*rd)(void *, uint8_t *, size_t), sp_board_decoder_t *dec)
{
    uint8_t buf[128];
    size_t n, off, used;
    sp_board_msg_t m;
    if (rd == NULL) return;
    while ((n = rd(app->hal.ctx, buf, sizeof buf)) > 0) {
        off = 0;
        while (off < n) {
            if (sp_board_decoder_feed(dec, buf + off, n - off, &used, &m)) handle(app, &m);
            off += used;
        }
    }
}

static void task_commands(sp_app_t *app)
{
    read_link(app, app->hal.link_read, &app->rx);
    read_link(app, app->hal.link2_read, &app->rx2);
}

static uint32_t rx_errors(const sp_board_decoder_t *d)
{
    return d->counters.crc_errors + d->counters.cobs_errors + d->counters.bad_length +
           d->counters.oversize + d->counters.version_mismatch;
}

static void task_status(sp_app_t *app, uint64_t now)
{
    sp_board_msg_t m;
    sp_board_status_t *s = &m.u.status;
    if (now < app->t_next_status_us) return;
    app->t_next_status_us += app->settings.status_period_us;
    if (app->t_next_status_us <= now) app->t_next_status_us = now + app->settings.status_period_us;
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_STATUS;
    s->uptime_us = now;
    s->boot_id = app->settings.boot_id;
    s->imu_samples = app->diag.imu_samples;
    s->dropped_samples = app->diag.dropped_samples;
    s->imu_errors = app->diag.imu_errors;
    s->tx_dropped_frames = app->diag.tx_dropped_frames;
    s->rts_lines = app->diag.rts_lines;
    s->rts_errors = app->diag.rts_errors;
    s->rx_frames = app->diag.rx_frames;
    s->rx_errors = rx_errors(&app->rx) + rx_errors(&app->rx2);
    if (app->imu.state == SP_SCH16T_RUNNING && !app->imu_fault) s->flags |= ST_IMU_OK;
    if (calibrating(app)) s->flags |= ST_CALIBRATING;
    else if (fusion_ready(app)) s->flags |= ST_GYRO_BIAS_VALID;
    if (app->diag.rts_lines > 0 && now - app->t_last_line_us < 2000000u) s->flags |= ST_RTS_ACTIVE;
    if (app->host_seen) s->flags |= ST_HOST_SEEN;
    s->reset_cause = 255;
    send(app, &m);
}

void sp_app_step(sp_app_t *app)
{
    uint64_t now = app->hal.now_us(app->hal.ctx);
    if (!app->info_sent) { /* BOARD_INFO is the first frame after boot, seq 0 */
        send_board_info(app);
        app->info_sent = 1;
    }
    task_sample(app, now);
    task_forward(app);
    task_commands(app);
    task_status(app, now);
}

uint64_t sp_app_next_due_us(const sp_app_t *app)
{
    uint64_t t = app->t_next_sample_us;
    if (app->imu.state != SP_SCH16T_RUNNING && app->imu.t_next_us > t) t = app->imu.t_next_us;
    return app->t_next_status_us < t ? app->t_next_status_us : t;
}
