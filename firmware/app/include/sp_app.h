/* sp_app.h - the Smart Prism board application: one main loop of time-controlled tasks, as the
 * paper's prototype (sample, check, filter, forward), over a HAL so that the same code runs on
 * the STM32H723 (ports/stm32h723) and on a host (tests, ports/host).
 *
 *   sample  : every imu_period_us, one SCH16T read (drivers/sp_sch16t) at its due time;
 *   check   : the driver's flags -> IMU_SAMPLE status bits; a flagged sample is sent (for the
 *             log) but never reaches the fusion;
 *   filter  : the fusion of firmware/core (ACF or ESKF, by setting) -> ATTITUDE, and POI after
 *             every accepted RTS epoch (docs/serial_protocol.md 3.8);
 *   forward : every RS-232 line (drivers/sp_rs232) -> RTS_LINE, decoded on the MCU (sp_gsi) for
 *             the fusion; STATUS every status_period_us; host commands answered with ACK.
 * The UART receive interrupt calls sp_rs232_isr_byte(&app->rs232, ...) directly.
 * Everything is statically sized; nothing blocks; the board link goes out through hal.link_write
 * one whole frame at a time (a frame the link cannot take is dropped and counted). Commands
 * come from hal.link_read and, if set, hal.link2_read, each with its own decoder; answers go
 * out on hal.link_write like the rest of the stream.
 */
#ifndef SP_APP_H
#define SP_APP_H

#include <stddef.h>
#include <stdint.h>

#include "sp_acf.h"
#include "sp_board.h"
#include "sp_eskf.h"
#include "sp_geometry.h"
#include "sp_geocom.h"
#include "sp_gsi.h"
#include "sp_rs232.h"
#include "sp_sch16t.h"
#include "sp_status.h"

#define SP_APP_FUSION_NONE 0 /* raw streams only (the host fuses) */
#define SP_APP_FUSION_ACF 1  /* the paper's adaptive complementary filter: POI without sigma */
#define SP_APP_FUSION_ESKF 2 /* the error-state Kalman filter: POI with sigma */

#define SP_APP_FW_MAJOR 0
#define SP_APP_FW_MINOR 4
#define SP_APP_FW_PATCH 0

typedef struct {
    sp_sch16t_spi_t spi;                                    /* the SCH16T's SPI frames */
    uint64_t (*now_us)(void *ctx);                          /* MCU time since boot, us */
    int (*link_write)(void *ctx, const uint8_t *frame, size_t n); /* 1 = whole frame queued */
    size_t (*link_read)(void *ctx, uint8_t *buf, size_t cap);     /* host -> board bytes */
    void *ctx;
    /* a second host link with its own frame decoder (USB-CDC next to the UART), NULL = none;
     * link_write carries the stream to every link (the port fans it out) */
    size_t (*link2_read)(void *ctx, uint8_t *buf, size_t cap);
} sp_app_hal_t;

typedef struct {
    uint32_t imu_period_us;      /* 10000 = 100 Hz (paper) */
    uint32_t status_period_us;   /* 1000000 */
    int32_t fusion;              /* SP_APP_FUSION_* */
    double rts_latency_s;        /* RTS epoch = first byte of its line - this (docs/frames.md) */
    uint32_t rts_stale_us;       /* POI flag RTS_FRESH while the newest epoch is younger */
    sp_helmert_t helmert;        /* RTS -> N */
    double lever_arm_imu_to_prism_m[3];
    double lever_arm_imu_to_poi_m[3];
    sp_sch16t_settings_t imu;
    sp_acf_settings_t acf;
    sp_eskf_settings_t eskf;
    sp_gsi_settings_t gsi;
    uint32_t rts_baud;           /* reported in BOARD_INFO, used for RTS_LINE duration */
    uint32_t boot_id;            /* random per boot (the port's RNG) */
    uint8_t board_uid[SP_BOARD_UID_SIZE];
    sp_geocom_settings_t geocom; /* %R1P lines: sp_geocom, the replies of geocom_rpc */
    int32_t geocom_rpc;          /* SP_GEOCOM_GET_SIMPLE_MEA (fused) or _GET_COORDINATE */
} sp_app_settings_t;

typedef struct {
    uint32_t imu_samples;        /* SCH16T reads */
    uint32_t dropped_samples;    /* sample periods missed (the loop came too late) */
    uint32_t imu_errors;         /* samples with an invalid status bit (not fused) */
    uint32_t tx_frames;          /* frames handed to the link */
    uint32_t tx_dropped_frames;  /* frames the link could not take */
    uint32_t rts_lines;          /* lines forwarded */
    uint32_t rts_errors;         /* lines lost to UART errors / overruns (sp_rs232 counters) */
    uint32_t rts_decoded;        /* GSI and GeoCOM observations decoded on the MCU */
    uint32_t rts_rejected[10];   /* by sp_gsi_reason_t; [0]: non-ASCII / unknown format */
    uint32_t rts_fused;          /* RTS epochs the fusion accepted */
    uint32_t poi_sent;           /* POI messages */
    uint32_t rx_frames;          /* valid host frames */
    uint32_t fusion_refused;     /* IMU samples the fusion refused (its own status) */
    uint32_t settings_applied;   /* SET_LEVER_ARMS / SET_HELMERT / SET_FUSION accepted */
    uint32_t settings_refused;   /* ... refused (out of range: nothing applied) */
    uint32_t rts_geocom_rejected[8]; /* GeoCOM lines by sp_geocom_reason_t ([0] unused) */
} sp_app_diag_t;

typedef struct {
    sp_app_settings_t settings;
    sp_app_hal_t hal;
    sp_sch16t_t imu;
    sp_rs232_t rs232;
    union {
        sp_acf_t acf;
        sp_eskf_t eskf;
    } fusion;
    sp_board_decoder_t rx;
    sp_board_decoder_t rx2;    /* link2_read: frames of the two links never mix */
    uint8_t tx_seq;
    uint8_t info_sent;
    uint8_t imu_fault;         /* the last sample was refused */
    uint8_t rts_rejected_last; /* the newest RTS epoch failed the gate */
    uint8_t yaw_set;
    uint8_t host_seen;
    uint8_t calibration_pending; /* START_CALIBRATION accepted, final ACK due */
    uint8_t calibration_seq;
    uint64_t t_next_sample_us;
    uint64_t t_next_status_us;
    uint64_t t_last_sample_us;
    uint64_t t_last_rts_epoch_us;
    uint8_t has_rts;
    uint64_t t_last_line_us;
    double P[SP_ESKF_NE * SP_ESKF_NE]; /* scratch: the ESKF covariance for sigma */
    sp_app_diag_t diag;
} sp_app_t;

/* Defaults: 100 Hz, 1 s STATUS, ACF, latency 0, stale 0.5 s, identity Helmert, zero lever arms. */
void sp_app_default_settings(sp_app_settings_t *s);
/* Validate every setting (SP_E_ARG and `app` untouched if any is bad) and boot at hal->now_us. */
sp_status_t sp_app_init(sp_app_t *app, const sp_app_settings_t *s, const sp_app_hal_t *hal);
/* One pass of the main loop: every task that is due at hal.now_us runs once. */
void sp_app_step(sp_app_t *app);
/* When the next task is due (the port may sleep until then, or an interrupt). */
uint64_t sp_app_next_due_us(const sp_app_t *app);

#endif /* SP_APP_H */
