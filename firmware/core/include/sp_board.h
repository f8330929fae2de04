/* sp_board.h - the Smart Prism board link of docs/serial_protocol.md (version 1.2):
 * CRC-32C, COBS, the 5-byte header, every message, a frame encoder and a streaming decoder
 * with the counters of the Python decoder (src/prism_ecu/sources/board_link.py).
 *
 * wire = 00 | COBS(header | payload | crc32c_le) | 00, header = version u8, type u8, seq u8,
 * length u16 le. All fields little-endian integers, serialised byte by byte (no packed structs).
 * COBS: Cheshire & Baker, IEEE/ACM Trans. Networking 7(2), 1999. CRC-32C: RFC 3720 B.4.
 */
#ifndef SP_BOARD_H
#define SP_BOARD_H

#include <stddef.h>
#include <stdint.h>

#include "sp_status.h"

/* SP_CDEF_BEGIN */
#define SP_BOARD_PROTOCOL_VERSION 1
#define SP_BOARD_HEADER_SIZE 5
#define SP_BOARD_CRC_SIZE 4
#define SP_BOARD_MAX_PAYLOAD 512
#define SP_BOARD_MAX_RAW_FRAME 521     /* header + payload + CRC */
#define SP_BOARD_MAX_ENCODED_FRAME 524 /* COBS worst case of 521 bytes */
#define SP_BOARD_MAX_WIRE_FRAME 526    /* with both delimiters */
#define SP_BOARD_UID_SIZE 12
#define SP_BOARD_MAX_RTS_LINE 256

#define SP_BOARD_MSG_BOARD_INFO 1
#define SP_BOARD_MSG_IMU_SAMPLE 2
#define SP_BOARD_MSG_ATTITUDE 3
#define SP_BOARD_MSG_RTS_LINE 4
#define SP_BOARD_MSG_STATUS 5
#define SP_BOARD_MSG_ACK 6
#define SP_BOARD_MSG_POI 7
#define SP_BOARD_MSG_HELLO 129
#define SP_BOARD_MSG_SET_YAW 130
#define SP_BOARD_MSG_SET_FILTER 131
#define SP_BOARD_MSG_START_CALIBRATION 132
#define SP_BOARD_MSG_SET_LEVER_ARMS 133 /* protocol 1.2: the board fusion's settings */
#define SP_BOARD_MSG_SET_HELMERT 134
#define SP_BOARD_MSG_SET_FUSION 135
#define SP_BOARD_PROTOCOL_MINOR 2

/* ACK.result (docs/serial_protocol.md 3.6) */
#define SP_BOARD_ACK_OK 0
#define SP_BOARD_ACK_ACCEPTED 1
#define SP_BOARD_ACK_UNKNOWN_COMMAND 2
#define SP_BOARD_ACK_BAD_LENGTH 3
#define SP_BOARD_ACK_INVALID_ARGUMENT 4
#define SP_BOARD_ACK_BUSY 5
#define SP_BOARD_ACK_UNSUPPORTED_VERSION 6
#define SP_BOARD_ACK_FAILED 7
#define SP_BOARD_ACK_LEVER_ARM_OUT_OF_RANGE 8
#define SP_BOARD_ACK_SCALE_OUT_OF_RANGE 9
#define SP_BOARD_ACK_NOT_A_ROTATION 10
#define SP_BOARD_ACK_TRANSLATION_OUT_OF_RANGE 11
#define SP_BOARD_ACK_UNKNOWN_ESTIMATOR 12
#define SP_BOARD_ACK_UNKNOWN_MODE 13
#define SP_BOARD_ACK_LATENCY_OUT_OF_RANGE 14

typedef struct {
    uint8_t protocol_major, protocol_minor, fw_major, fw_minor, fw_patch;
    uint32_t fw_build;
    uint8_t board_uid[12];
    uint8_t hw_revision, imu_type;
    uint16_t imu_rate_raw, attitude_rate_raw, status_period_ms;
    uint32_t rts_baud, boot_id;
} sp_board_info_t;                         /* 0x01, 37 bytes */

typedef struct {
    uint64_t t_us;
    int32_t gyro_raw[3];                   /* 1e-7 rad/s, sensor axes */
    int32_t accel_raw[3];                  /* 1e-6 m/s^2 */
    int16_t temp_raw;                      /* 0.01 degC */
    uint16_t status;
} sp_board_imu_sample_t;                   /* 0x02, 36 bytes */

typedef struct {
    uint64_t t_us;
    int32_t roll_raw, pitch_raw, yaw_raw;  /* 1e-7 rad */
    uint16_t alpha_dyn_raw;                /* 1e-4 */
    uint16_t status;
} sp_board_attitude_t;                     /* 0x03, 24 bytes */

typedef struct {
    uint64_t t_start_us;
    uint32_t duration_us;
    uint8_t port, flags;
    uint16_t line_len;                     /* 1 ... 256 */
    uint8_t line[256];
} sp_board_rts_line_t;                     /* 0x04, 14 + n bytes */

typedef struct {
    uint64_t uptime_us;
    uint32_t boot_id, imu_samples, dropped_samples, imu_errors, tx_dropped_frames, rts_lines,
        rts_errors, rx_frames, rx_errors;
    uint16_t flags;
    uint8_t reset_cause;
} sp_board_status_t;                       /* 0x05, 47 bytes */

typedef struct { uint8_t cmd_type, cmd_seq, result; } sp_board_ack_t;          /* 0x06 */

typedef struct {
    uint64_t t_us;                         /* MCU time the POI refers to */
    int64_t x_n_raw, y_n_raw, z_n_raw;     /* POI in N, 1e-5 m */
    uint32_t sigma_x_n_raw, sigma_y_n_raw, sigma_z_n_raw; /* 1-sigma, 1e-5 m; 0xFFFFFFFF n/a */
    int32_t roll_raw, pitch_raw, yaw_raw;  /* 1e-7 rad */
    uint32_t rts_age_us;                   /* 0xFFFFFFFF: no RTS epoch yet */
    uint8_t quality, estimator;
    uint16_t flags;
} sp_board_poi_t;                          /* 0x07, 64 bytes (protocol 1.1) */
typedef struct { uint8_t protocol_major, protocol_minor; } sp_board_hello_t;   /* 0x81 */
typedef struct { int32_t yaw_raw; } sp_board_set_yaw_t;                        /* 0x82 */
typedef struct {
    uint16_t alpha_base_raw, delta_a_threshold_raw;
    uint8_t flags;
} sp_board_set_filter_t;                                                       /* 0x83 */
typedef struct { uint8_t kind; uint16_t n_samples; } sp_board_start_calibration_t; /* 0x84 */
typedef struct {
    int32_t prism_x_raw, prism_y_raw, prism_z_raw; /* IMU -> prism, body, 1e-6 m */
    int32_t poi_x_raw, poi_y_raw, poi_z_raw;       /* IMU -> POI */
} sp_board_set_lever_arms_t;                                                   /* 0x85, 24 B */
typedef struct {
    int32_t scale_ppb;                     /* (s - 1), 1e-9 */
    int32_t R_raw[9];                      /* RTS -> N rotation, row-major, 1e-9 */
    int64_t t_raw[3];                      /* translation, 1e-5 m */
} sp_board_set_helmert_t;                                                      /* 0x86, 64 B */
typedef struct {
    uint8_t estimator;                     /* 0 ACF, 1 ESKF (as POI.estimator) */
    uint8_t mode;                          /* 0 pole, 1 vehicle, 2 free (SP_ESKF_MODE_*) */
    uint32_t rts_latency_us;               /* 0 ... 2 000 000 */
    uint8_t flags;                         /* none defined: 0 */
} sp_board_set_fusion_t;                                                       /* 0x87, 7 B */

typedef struct {
    uint8_t type;                          /* SP_BOARD_MSG_* */
    uint8_t seq;                           /* header seq */
    union {
        sp_board_info_t board_info;
        sp_board_imu_sample_t imu_sample;
        sp_board_attitude_t attitude;
        sp_board_rts_line_t rts_line;
        sp_board_status_t status;
        sp_board_ack_t ack;
        sp_board_poi_t poi;
        sp_board_hello_t hello;
        sp_board_set_yaw_t set_yaw;
        sp_board_set_filter_t set_filter;
        sp_board_start_calibration_t start_calibration;
        sp_board_set_lever_arms_t set_lever_arms;
        sp_board_set_helmert_t set_helmert;
        sp_board_set_fusion_t set_fusion;
    } u;
} sp_board_msg_t;

typedef struct {
    uint32_t bytes_in, frames_ok, crc_errors, cobs_errors, bad_length, oversize, unknown_type,
        version_mismatch, seq_gaps, lost_frames, duplicates;
    int32_t last_foreign_version;          /* -1: none seen */
} sp_board_counters_t;

typedef struct {
    uint8_t buf[524];                      /* the current chunk, up to the next 0x00 */
    uint16_t len;
    uint8_t discard;                       /* skipping the tail of an oversize chunk */
    int16_t last_seq;                      /* -1: no sequence yet */
    sp_board_counters_t counters;
} sp_board_decoder_t;

/* CRC-32C (Castagnoli), continuing from a previous result (0 to start). */
uint32_t sp_crc32c(uint32_t crc, const uint8_t *data, size_t n);
/* COBS encode n bytes; SP_E_BUFFER if cap is too small. */
sp_status_t sp_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_len);
/* COBS decode (input free of 0x00); SP_E_FRAMING for invalid COBS, SP_E_BUFFER for cap. */
sp_status_t sp_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_len);
/* Payload size of a message (RTS_LINE: 14 + line_len); 0 for an unknown type. */
size_t sp_board_payload_size(const sp_board_msg_t *msg);
/* Serialise / parse a payload (parse: SP_E_UNKNOWN_MSG, SP_E_LENGTH for a wrong size). */
sp_status_t sp_board_payload_write(const sp_board_msg_t *msg, uint8_t *out, size_t cap,
                                   size_t *out_len);
sp_status_t sp_board_payload_parse(uint8_t type, const uint8_t *payload, size_t n,
                                   sp_board_msg_t *msg);
/* Wire bytes of msg with header seq (msg->seq ignored): 00 COBS(...) 00. */
sp_status_t sp_board_encode(const sp_board_msg_t *msg, uint8_t seq, uint8_t *out, size_t cap,
                            size_t *out_len);
/* Range checks of a fusion settings command (0x85-0x87): SP_BOARD_ACK_OK when the board may
 * apply it, else the refusal's SP_BOARD_ACK_* reason (docs/serial_protocol.md 3.9); OK for
 * every other type. Pure: the app decides what applying means. */
uint8_t sp_board_command_refusal(const sp_board_msg_t *msg);
void sp_board_decoder_init(sp_board_decoder_t *dec);
/* Forget the sequence (reconnect): the next frame counts no gap. */
void sp_board_decoder_resync(sp_board_decoder_t *dec);
/* Drop a partial frame and the sequence state (new connection); counters kept. */
void sp_board_decoder_reset(sp_board_decoder_t *dec);
/* Consume bytes until one message is complete (returns 1, *msg filled) or the input is used
 * up (returns 0); *consumed says how many bytes were taken. Never fails on bad input: every
 * rejected chunk lands in exactly one counter, as the Python decoder. */
int sp_board_decoder_feed(sp_board_decoder_t *dec, const uint8_t *data, size_t n,
                          size_t *consumed, sp_board_msg_t *msg);
/* SP_CDEF_END */

#endif /* SP_BOARD_H */
