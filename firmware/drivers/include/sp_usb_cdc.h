/* sp_usb_cdc.h - a full-speed USB device with one CDC-ACM function (a virtual COM port) for the
 * board link: the portable part. Descriptors, the chapter 9 control-transfer state machine,
 * the CDC/PSTN class requests, a TX ring the application's board stream writes into, bulk IN
 * packetising into 64-byte packets (a zero-length packet when a transfer ends on a packet
 * boundary) and an RX ring for the command parser. The registers are behind sp_usb_hal_t
 * (ports/stm32h723/sp_otg.c for the STM32H723's OTG_HS core; a scripted host in the tests).
 *
 * Written from: USB 2.0 specification (usb.org, 2000) chapter 9 (9.3 requests, 9.4 standard
 * requests, 9.6 descriptors) and 5.5.3 / 8.5.3 (control transfers, data stage ends with a short
 * or zero-length packet); USB Class Definitions for Communications Devices 1.2 (CDC 1.2:
 * 5.2.3 functional descriptors, header / union) and the PSTN Devices subclass 1.2 (PSTN 1.2:
 * 5.3.1 call management, 5.3.2 abstract control management, 6.3.10-6.3.12 SET_LINE_CODING,
 * GET_LINE_CODING, SET_CONTROL_LINE_STATE, 6.5.4 SERIAL_STATE).
 *
 * Concurrency: the sp_usb_on_* event functions run in the USB interrupt; sp_usb_cdc_write()
 * and sp_usb_cdc_read() in the main loop. The port masks the USB interrupt around the latter
 * (they touch the ring indices and may start a packet). No malloc, no I/O.
 *
 * TX policy while the host has not opened the port (not configured, or DTR low): frames are
 * DROPPED and counted (tx_dropped_closed), never held: the board stream is real time, a backlog
 * of stale IMU samples delivered when a terminal opens the port is worse than none, and the
 * host's decoder resynchronises on the next COBS delimiter. When DTR falls the ring is flushed
 * (tx_flushed_bytes) for the same reason.
 */
#ifndef SP_USB_CDC_H
#define SP_USB_CDC_H

#include <stddef.h>
#include <stdint.h>

#define SP_USB_EP0_SIZE 64u
#define SP_USB_BULK_SIZE 64u         /* full-speed bulk max packet size (USB 2.0 5.8.3) */
#define SP_USB_NOTIFY_SIZE 16u       /* interrupt IN: one SERIAL_STATE (10 bytes) per packet */
#define SP_USB_EP_DATA_OUT 0x01u     /* bulk OUT: host -> board commands */
#define SP_USB_EP_DATA_IN 0x81u      /* bulk IN: the board stream */
#define SP_USB_EP_NOTIFY 0x82u       /* interrupt IN: SERIAL_STATE */
#define SP_USB_TX_RING 4096u         /* power of two; > one second of board stream at 1 kB/s */
#define SP_USB_RX_RING 512u          /* power of two; >= 2 bulk packets */
#define SP_USB_SERIAL_CHARS 24u      /* the 96-bit UID as hex */
#define SP_USB_VID 0x1209u           /* pid.codes open-source VID */
#define SP_USB_PID 0x0001u           /* pid.codes "Test PID": private testing only, see docs */
#define SP_USB_CONFIG_DESC_LEN 67u   /* 9 + 9 + 5 + 5 + 4 + 5 + 7 + 9 + 7 + 7 */

/* what the register layer offers (one function per hardware action) */
typedef struct {
    /* queue ONE packet of n <= max packet bytes (n = 0: a zero-length packet) on IN endpoint
     * ep (0, 1, 2); completion comes back as sp_usb_on_in_complete(). */
    void (*ep_in)(void *ctx, uint8_t ep, const uint8_t *data, size_t n);
    /* allow one more OUT packet on endpoint ep (1): until then the core NAKs the host */
    void (*ep_out_arm)(void *ctx, uint8_t ep);
    /* endpoint 0: protocol stall (both directions, cleared by the next SETUP, USB 2.0 8.5.3.4) */
    void (*ep0_stall)(void *ctx);
    /* set (1) or clear (0) the halt of a non-control endpoint address (0x01, 0x81, 0x82) */
    void (*ep_halt)(void *ctx, uint8_t ep_addr, int halt);
    /* the device address from SET_ADDRESS (the OTG core applies it before the status stage) */
    void (*set_address)(void *ctx, uint8_t address);
    /* 1: activate the class endpoints (SET_CONFIGURATION 1); 0: deactivate them */
    void (*configure)(void *ctx, int on);
    void *ctx;
} sp_usb_hal_t;

/* PSTN 1.2 6.3.11 Table 17: line coding (7 bytes on the wire, little endian) */
typedef struct {
    uint32_t dte_rate_bps;
    uint8_t char_format; /* 0: 1 stop bit, 1: 1.5, 2: 2 */
    uint8_t parity;      /* 0 none, 1 odd, 2 even, 3 mark, 4 space */
    uint8_t data_bits;   /* 5, 6, 7, 8 or 16 */
} sp_usb_line_coding_t;

typedef struct {
    uint32_t bus_resets;
    uint32_t setups;             /* SETUP packets */
    uint32_t stalls;             /* requests answered with a protocol stall (unsupported/bad) */
    uint32_t tx_bytes;           /* bytes sent on bulk IN */
    uint32_t tx_packets;         /* bulk IN packets, ZLPs included */
    uint32_t tx_zlps;            /* zero-length packets ending a transfer on a 64-byte boundary */
    uint32_t tx_dropped_closed;  /* frames refused: not configured or DTR low */
    uint32_t tx_dropped_full;    /* frames refused: TX ring full */
    uint32_t tx_flushed_bytes;   /* bytes discarded from the ring when DTR fell / bus reset */
    uint32_t rx_bytes;           /* bulk OUT bytes into the RX ring */
    uint32_t rx_overflow_bytes;  /* OUT bytes that did not fit (cannot happen with arming) */
    uint32_t notifications;      /* SERIAL_STATE sent */
} sp_usb_diag_t;

typedef enum {
    SP_USB_CTRL_IDLE = 0,
    SP_USB_CTRL_DATA_IN,   /* sending a data stage to the host */
    SP_USB_CTRL_DATA_OUT,  /* receiving a data stage (SET_LINE_CODING) */
    SP_USB_CTRL_STATUS_IN, /* our zero-length status packet is queued */
    SP_USB_CTRL_STATUS_OUT /* waiting for the host's zero-length status packet */
} sp_usb_ctrl_state_t;

typedef struct {
    sp_usb_hal_t hal;
    /* chapter 9 device state (9.1.1): default (address 0) / address / configured */
    uint8_t address;
    uint8_t pending_address;
    uint8_t configuration;       /* 0 or 1 */
    uint8_t halted_in, halted_out, halted_notify;
    /* control transfer */
    sp_usb_ctrl_state_t ctrl;
    uint8_t setup[8];
    const uint8_t *ctrl_data;    /* data stage IN: what is left */
    size_t ctrl_left;
    uint8_t ctrl_zlp;            /* a ZLP must end this data stage */
    uint8_t ctrl_buf[SP_USB_EP0_SIZE];
    size_t ctrl_out_len, ctrl_out_got;
    /* CDC state */
    sp_usb_line_coding_t line;
    uint8_t line_wire[7];        /* GET_LINE_CODING answer */
    uint16_t control_lines;      /* SET_CONTROL_LINE_STATE wValue: bit 0 DTR, bit 1 RTS */
    uint8_t notify_busy;
    uint8_t notify_pending;
    uint8_t notify_buf[10];
    /* the serial-number string (iSerialNumber 3): the UID in hex, set at init */
    char serial[SP_USB_SERIAL_CHARS + 1];
    /* bulk IN */
    uint8_t tx[SP_USB_TX_RING];
    uint32_t tx_head, tx_tail;   /* head: main loop writes, tail: bytes handed to the core */
    uint8_t in_busy;             /* a bulk IN packet is in the core */
    size_t in_last_len;          /* length of the packet in the core */
    uint8_t in_pkt[SP_USB_BULK_SIZE];
    /* bulk OUT */
    uint8_t rx[SP_USB_RX_RING];
    uint32_t rx_head, rx_tail;
    uint8_t out_armed;
    sp_usb_diag_t diag;
} sp_usb_cdc_t;

/* Device (18 bytes) and configuration (67 bytes, with its interfaces and endpoints) descriptors. */
extern const uint8_t sp_usb_device_desc[18];
extern const uint8_t sp_usb_config_desc[SP_USB_CONFIG_DESC_LEN];

/* Reset to the default state; uid (96 bits, may be NULL) becomes the serial-number string. */
void sp_usb_cdc_init(sp_usb_cdc_t *u, const sp_usb_hal_t *hal, const uint8_t uid[12]);

/* ---- events from the register layer (interrupt context) ---- */
void sp_usb_on_bus_reset(sp_usb_cdc_t *u);
void sp_usb_on_setup(sp_usb_cdc_t *u, const uint8_t setup[8]);
/* an OUT data packet on endpoint ep (0: control data / status stage, 1: bulk) */
void sp_usb_on_out(sp_usb_cdc_t *u, uint8_t ep, const uint8_t *data, size_t n);
/* the IN packet queued on endpoint ep went to the host */
void sp_usb_on_in_complete(sp_usb_cdc_t *u, uint8_t ep);

/* ---- application side (main loop, USB interrupt masked by the port) ---- */
/* 1: the host has the port open (configured and DTR high) */
int sp_usb_cdc_is_open(const sp_usb_cdc_t *u);
/* queue one whole frame; 1 = queued, 0 = dropped and counted (closed or ring full) */
int sp_usb_cdc_write(sp_usb_cdc_t *u, const uint8_t *frame, size_t n);
/* take up to cap received bytes (host commands); re-arms bulk OUT when room is back */
size_t sp_usb_cdc_read(sp_usb_cdc_t *u, uint8_t *buf, size_t cap);

#endif /* SP_USB_CDC_H */
