/* main.c - the board application (firmware/app) on Linux: the same sp_app over a host HAL.
 *
 *   prism_board_host RECORDING [--port N] [--fusion none|acf|eskf] [--fast] [--linger-s S]
 *
 * RECORDING is a text file (written by tests/firmware/test_host_port.py from a simulator run):
 *   imu T GX GY GZ AX AY AZ          IMU sample at recording time T (s): rad/s, m/s^2, sensor axes
 *   rts T HEX                        an RS-232 line (hex bytes, CR LF included) whose last byte
 *                                    leaves the CS20 at T (s)
 *   baud B                           the RS-232 baud rate (115200)
 *   lever PX PY PZ QX QY QZ          lever arms IMU -> prism, IMU -> POI (m, body), for the
 *                                    board's own fusion (optional)
 *   latency S                        RTS latency (s): epoch = first byte - S (optional)
 *   helmert S R00 .. R22 TX TY TZ    RTS -> N for the board's own fusion (optional)
 * The SCH16T is the SPI-transaction model of drivers/tests/sch16t_model.h (48-bit frames with
 * CRC-8, off-frame, status registers) holding the recorded sample of the current MCU time,
 * quantised to the sensor's 20-bit counts; the RS-232 bytes go through sp_rs232_isr_byte at their
 * MCU times (one 10-bit character per byte); the board link is served on 127.0.0.1:N (TCP).
 * The MCU clock is simulated and event driven (every task runs exactly at its due time) and,
 * unless --fast, paced to the wall clock from the moment a client connects.
 */
#define _DEFAULT_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "sch16t_model.h"
#include "sp_app.h"

#define MAX_LINE 600
#define OUT_BYTES (1u << 20)

typedef struct {
    double t_s, gyro[3], accel[3];
} imu_row_t;

typedef struct {
    double t_s;
    uint16_t n;
    uint8_t bytes[MAX_LINE / 2];
} rts_row_t;

static imu_row_t *imu;
static size_t n_imu;
static rts_row_t *rts;
static size_t n_rts;
static uint32_t baud = 115200;
static double lever_prism[3], lever_poi[3], latency_s;
static sp_helmert_t helmert = {1.0, {1, 0, 0, 0, 1, 0, 0, 0, 1}, {0, 0, 0}};

static sp_app_t app;
static model_t sch16t;
static uint64_t mcu_now;    /* the simulated MCU time, us */
static int64_t offset_us;   /* MCU time = recording time + offset */
static int have_offset;
static int client = -1;
static uint8_t out[OUT_BYTES];
static size_t out_len;

static uint64_t hal_now(void *ctx)
{
    (void)ctx;
    return mcu_now;
}

static int hal_write(void *ctx, const uint8_t *frame, size_t n)
{
    (void)ctx;
    if (out_len + n > sizeof out) return 0; /* the host does not read: whole frames dropped */
    memcpy(out + out_len, frame, n);
    out_len += n;
    return 1;
}

static size_t hal_read(void *ctx, uint8_t *buf, size_t cap)
{
    ssize_t r;
    (void)ctx;
    if (client < 0) return 0;
    r = recv(client, buf, cap, MSG_DONTWAIT);
    return r > 0 ? (size_t)r : 0;
}

static void flush_out(void)
{
    size_t off = 0;
    if (client < 0) {
        out_len = 0;
        return;
    }
    while (off < out_len) {
        ssize_t w = send(client, out + off, out_len - off, MSG_DONTWAIT | MSG_NOSIGNAL);
        if (w <= 0) break;
        off += (size_t)w;
    }
    memmove(out, out + off, out_len - off);
    out_len -= off;
}

static int hexval(int c) { return c <= '9' ? c - '0' : (c | 0x20) - 'a' + 10; }

static int load(const char *path)
{
    FILE *f = fopen(path, "r");
    char buf[2 * MAX_LINE];
    size_t cap_imu = 1024, cap_rts = 256;
    if (!f) return 0;
    imu = malloc(cap_imu * sizeof *imu);
    rts = malloc(cap_rts * sizeof *rts);
    while (fgets(buf, sizeof buf, f)) {
        if (strncmp(buf, "imu ", 4) == 0) {
            imu_row_t r;
            if (sscanf(buf + 4, "%lf %lf %lf %lf %lf %lf %lf", &r.t_s, &r.gyro[0], &r.gyro[1],
                       &r.gyro[2], &r.accel[0], &r.accel[1], &r.accel[2]) != 7)
                return 0;
            if (n_imu == cap_imu) imu = realloc(imu, (cap_imu *= 2) * sizeof *imu);
            imu[n_imu++] = r;
        } else if (strncmp(buf, "rts ", 4) == 0) {
            rts_row_t r;
            char hex[MAX_LINE + 2];
            size_t k, len;
            if (sscanf(buf + 4, "%lf %601s", &r.t_s, hex) != 2) return 0;
            len = strlen(hex) / 2;
            if (len == 0 || len > sizeof r.bytes) return 0;
            for (k = 0; k < len; k++)
                r.bytes[k] = (uint8_t)(hexval(hex[2 * k]) * 16 + hexval(hex[2 * k + 1]));
            r.n = (uint16_t)len;
            if (n_rts == cap_rts) rts = realloc(rts, (cap_rts *= 2) * sizeof *rts);
            rts[n_rts++] = r;
        } else if (strncmp(buf, "baud ", 5) == 0) {
            baud = (uint32_t)strtoul(buf + 5, NULL, 10);
        } else if (strncmp(buf, "latency ", 8) == 0) {
            latency_s = strtod(buf + 8, NULL);
        } else if (strncmp(buf, "helmert ", 8) == 0) {
            sp_helmert_t *h = &helmert;
            if (sscanf(buf + 8, "%lf %lf %lf %lf %lf %lf %lf %lf %lf %lf %lf %lf %lf", &h->scale,
                       &h->R[0], &h->R[1], &h->R[2], &h->R[3], &h->R[4], &h->R[5], &h->R[6],
                       &h->R[7], &h->R[8], &h->t_m[0], &h->t_m[1], &h->t_m[2]) != 13)
                return 0;
        } else if (strncmp(buf, "lever ", 6) == 0) {
            if (sscanf(buf + 6, "%lf %lf %lf %lf %lf %lf", &lever_prism[0], &lever_prism[1],
                       &lever_prism[2], &lever_poi[0], &lever_poi[1], &lever_poi[2]) != 6)
                return 0;
        }
    }
    fclose(f);
    return n_imu > 0 && baud > 0;
}

/* the recorded sample for MCU time t (nearest), as SCH16T 20-bit counts in the model */
static void load_sample(uint64_t t_mcu)
{
    static size_t i;
    double t = ((double)((int64_t)t_mcu - offset_us)) * 1e-6;
    int k;
    while (i + 1 < n_imu && fabs(imu[i + 1].t_s - t) <= fabs(imu[i].t_s - t)) i++;
    for (k = 0; k < 3; k++) {
        double g = imu[i].gyro[k] * 57.29577951308232 * app.imu.rate_lsb_per_dps;
        double a = imu[i].accel[k] * app.imu.acc_lsb_per_ms2;
        sch16t.data20[SP_SCH16T_RATE_X2 + k] = (int32_t)fmax(fmin(llround(g), 524287), -524288);
        sch16t.data20[SP_SCH16T_ACC_X2 + k] = (int32_t)fmax(fmin(llround(a), 524287), -524288);
    }
}

static uint64_t wall_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static void sleep_until(uint64_t wall0, uint64_t t_mcu)
{
    uint64_t target = wall0 + t_mcu, now = wall_us();
    if (target > now) {
        struct timespec ts;
        uint64_t d = target - now;
        ts.tv_sec = (time_t)(d / 1000000u);
        ts.tv_nsec = (long)(d % 1000000u) * 1000;
        nanosleep(&ts, NULL);
    }
}

int main(int argc, char **argv)
{
    sp_app_settings_t s;
    sp_app_hal_t hal;
    int port = 0, fast = 0, srv, i, one = 1;
    double linger_s = 0.0;
    struct sockaddr_in addr;
    socklen_t alen = sizeof addr;
    size_t next_rts = 0, next_byte = 0;
    uint64_t wall0, t_end;
    const char *fusion = "eskf";
    if (argc < 2) {
        fprintf(stderr, "usage: %s RECORDING [--port N] [--fusion none|acf|eskf] [--fast]\n", argv[0]);
        return 2;
    }
    for (i = 2; i < argc; i++) {
        if (!strcmp(argv[i], "--port") && i + 1 < argc) port = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--fusion") && i + 1 < argc) fusion = argv[++i];
        else if (!strcmp(argv[i], "--fast")) fast = 1;
        else if (!strcmp(argv[i], "--linger-s") && i + 1 < argc) linger_s = atof(argv[++i]);
        else {
            fprintf(stderr, "%s: unknown argument %s\n", argv[0], argv[i]);
            return 2;
        }
    }
    if (!load(argv[1])) {
        fprintf(stderr, "%s: cannot read the recording %s\n", argv[0], argv[1]);
        return 2;
    }
    srv = socket(AF_INET, SOCK_STREAM, 0);
    setsockopt(srv, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = htons((uint16_t)port);
    if (bind(srv, (struct sockaddr *)&addr, sizeof addr) || listen(srv, 1) ||
        getsockname(srv, (struct sockaddr *)&addr, &alen)) {
        fprintf(stderr, "%s: cannot listen on 127.0.0.1:%d: %s\n", argv[0], port, strerror(errno));
        return 2;
    }
    printf("prism_board_host: board link on socket://127.0.0.1:%d\n", ntohs(addr.sin_port));
    fflush(stdout);
    client = accept(srv, NULL, NULL);
    if (client < 0) return 2;
    setsockopt(client, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);

    model_init(&sch16t);
    sp_app_default_settings(&s);
    s.fusion = !strcmp(fusion, "none") ? SP_APP_FUSION_NONE
               : !strcmp(fusion, "acf") ? SP_APP_FUSION_ACF : SP_APP_FUSION_ESKF;
    s.rts_baud = baud;
    s.rts_latency_s = latency_s;
    s.helmert = helmert;
    s.boot_id = 0x0B0A12D5u;
    memcpy(s.board_uid, "HOST-PORT-01", SP_BOARD_UID_SIZE);
    for (i = 0; i < 3; i++) {
        s.lever_arm_imu_to_prism_m[i] = lever_prism[i];
        s.lever_arm_imu_to_poi_m[i] = lever_poi[i];
    }
    hal.spi.transfer = model_transfer;
    hal.spi.ctx = &sch16t;
    hal.now_us = hal_now;
    hal.link_write = hal_write;
    hal.link_read = hal_read;
    hal.link2_read = NULL; /* one link (TCP) on the host */
    hal.ctx = NULL;
    if (sp_app_init(&app, &s, &hal) != SP_OK) {
        fprintf(stderr, "%s: settings refused\n", argv[0]);
        return 2;
    }
    wall0 = wall_us();
    t_end = UINT64_MAX;
    for (;;) {
        uint64_t t_app = sp_app_next_due_us(&app), t_byte = UINT64_MAX;
        if (have_offset && next_rts < n_rts) { /* byte i of line L: t_end - duration + i char */
            const rts_row_t *r = &rts[next_rts];
            double char_us = 10.0e6 / baud;
            double t_last = r->t_s * 1e6 + (double)offset_us;
            t_byte = (uint64_t)llround(t_last - r->n * char_us + next_byte * char_us);
        }
        if (t_app < mcu_now) t_app = mcu_now;
        if (t_byte < t_app) {
            if (!fast) sleep_until(wall0, t_byte);
            mcu_now = t_byte > mcu_now ? t_byte : mcu_now;
            sp_rs232_isr_byte(&app.rs232, rts[next_rts].bytes[next_byte], 0, mcu_now);
            if (++next_byte == rts[next_rts].n) {
                next_byte = 0;
                next_rts++;
            }
            continue;
        }
        if (t_app >= t_end) break;
        if (!fast) sleep_until(wall0, t_app);
        mcu_now = t_app;
        if (!have_offset && app.imu.state == SP_SCH16T_RUNNING &&
            mcu_now >= app.t_next_sample_us) {
            /* the first sample slot after start-up is the recording's first IMU sample */
            offset_us = (int64_t)app.t_next_sample_us - llround(imu[0].t_s * 1e6);
            have_offset = 1;
            t_end = (uint64_t)(llround(imu[n_imu - 1].t_s * 1e6) + offset_us +
                               llround(linger_s * 1e6) + 1); /* the last sample included */
            while (next_rts < n_rts && rts[next_rts].t_s < imu[0].t_s) next_rts++;
            if (!fast) /* CLOCK_MONOTONIC: Python's time.monotonic() on Linux */
                printf("prism_board_host: simulator time 0 = monotonic %.6f\n",
                       ((double)wall0 + (double)offset_us) * 1e-6);
            fflush(stdout);
        }
        if (have_offset && mcu_now >= app.t_next_sample_us) load_sample(mcu_now);
        sp_app_step(&app);
        flush_out();
    }
    flush_out();
    printf("prism_board_host: offset %lld us; imu_samples %u, imu_errors %u, dropped %u, rts_lines %u,"
           " rts_decoded %u, rts_fused %u, poi_sent %u, tx_frames %u, tx_dropped %u\n",
           (long long)offset_us, app.diag.imu_samples, app.diag.imu_errors,
           app.diag.dropped_samples, app.diag.rts_lines, app.diag.rts_decoded, app.diag.rts_fused,
           app.diag.poi_sent, app.diag.tx_frames, app.diag.tx_dropped_frames);
    close(client);
    close(srv);
    return 0;
}
