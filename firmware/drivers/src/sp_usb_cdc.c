/* sp_usb_cdc.c - portable full-speed USB device with one CDC-ACM function (see sp_usb_cdc.h for
 * the specifications it is written from and the TX policy). */
#include "sp_usb_cdc.h"

#include <string.h>

/* USB 2.0 Table 9-4 request codes, Table 9-5 descriptor types, Table 9-6 feature selectors */
#define REQ_GET_STATUS 0x00u
#define REQ_CLEAR_FEATURE 0x01u
#define REQ_SET_FEATURE 0x03u
#define REQ_SET_ADDRESS 0x05u
#define REQ_GET_DESCRIPTOR 0x06u
#define REQ_GET_CONFIGURATION 0x08u
#define REQ_SET_CONFIGURATION 0x09u
#define REQ_GET_INTERFACE 0x0Au
#define REQ_SET_INTERFACE 0x0Bu
#define DESC_DEVICE 1u
#define DESC_CONFIGURATION 2u
#define DESC_STRING 3u
#define FEATURE_ENDPOINT_HALT 0u
/* PSTN 1.2 Table 13 class request codes, Table 30 notification code */
#define CDC_SET_LINE_CODING 0x20u
#define CDC_GET_LINE_CODING 0x21u
#define CDC_SET_CONTROL_LINE_STATE 0x22u
#define CDC_NOTIFY_SERIAL_STATE 0x20u
#define CDC_DTR 0x01u
#define CDC_IF_COMM 0u
#define CDC_IF_DATA 1u

#define LO(x) ((uint8_t)((x) & 0xFFu))
#define HI(x) ((uint8_t)(((x) >> 8) & 0xFFu))

/* USB 2.0 9.6.1 Table 9-8 */
const uint8_t sp_usb_device_desc[18] = {
    18, DESC_DEVICE,
    0x00, 0x02,             /* bcdUSB 2.00 */
    0x02, 0x00, 0x00,       /* bDeviceClass CDC (CDC 1.2 Table 2; class at device level), sub, protocol */
    SP_USB_EP0_SIZE,        /* bMaxPacketSize0 */
    LO(SP_USB_VID), HI(SP_USB_VID), LO(SP_USB_PID), HI(SP_USB_PID),
    0x00, 0x01,             /* bcdDevice 1.00 */
    1, 2, 3,                /* iManufacturer, iProduct, iSerialNumber */
    1                       /* bNumConfigurations */
};

/* USB 2.0 9.6.3 (configuration), 9.6.5 (interface), 9.6.6 (endpoint); CDC 1.2 5.2.3.1 header,
 * 5.2.3.2 union (CDC 1.2 Table 15/16); PSTN 1.2 5.3.1 call management, 5.3.2 ACM. */
const uint8_t sp_usb_config_desc[SP_USB_CONFIG_DESC_LEN] = {
    9, DESC_CONFIGURATION, LO(SP_USB_CONFIG_DESC_LEN), HI(SP_USB_CONFIG_DESC_LEN),
    2,              /* bNumInterfaces: communication + data */
    1, 0,           /* bConfigurationValue, iConfiguration */
    0x80, 50,       /* bmAttributes: bus powered (bit 7 reserved, set); bMaxPower 100 mA */
    /* interface 0: communication class, abstract control model, no AT protocol */
    9, 4, CDC_IF_COMM, 0, 1, 0x02, 0x02, 0x00, 0,
    5, 0x24, 0x00, 0x20, 0x01,          /* CS_INTERFACE header, bcdCDC 1.20 */
    5, 0x24, 0x01, 0x00, CDC_IF_DATA,   /* call management: none, data interface 1 */
    4, 0x24, 0x02, 0x02,                /* ACM: line coding + serial state (bit 1) */
    5, 0x24, 0x06, CDC_IF_COMM, CDC_IF_DATA, /* union: master 0, slave 1 */
    7, 5, SP_USB_EP_NOTIFY, 0x03, LO(SP_USB_NOTIFY_SIZE), HI(SP_USB_NOTIFY_SIZE), 16, /* 16 ms */
    /* interface 1: data class, two bulk endpoints */
    9, 4, CDC_IF_DATA, 0, 2, 0x0A, 0x00, 0x00, 0,
    7, 5, SP_USB_EP_DATA_OUT, 0x02, LO(SP_USB_BULK_SIZE), HI(SP_USB_BULK_SIZE), 0,
    7, 5, SP_USB_EP_DATA_IN, 0x02, LO(SP_USB_BULK_SIZE), HI(SP_USB_BULK_SIZE), 0,
};

static const uint8_t lang_desc[4] = {4, DESC_STRING, 0x09, 0x04}; /* LANGID 0x0409 en-US */
static const char *const strings[3] = {"prism-ecu", "Smart Prism board", NULL};
static const uint8_t zero2[2] = {0, 0};

static uint32_t tx_used(const sp_usb_cdc_t *u) { return u->tx_head - u->tx_tail; }
static uint32_t rx_free(const sp_usb_cdc_t *u) { return SP_USB_RX_RING - (u->rx_head - u->rx_tail); }

static void encode_line(sp_usb_cdc_t *u)
{
    uint32_t r = u->line.dte_rate_bps;
    u->line_wire[0] = (uint8_t)r;
    u->line_wire[1] = (uint8_t)(r >> 8);
    u->line_wire[2] = (uint8_t)(r >> 16);
    u->line_wire[3] = (uint8_t)(r >> 24);
    u->line_wire[4] = u->line.char_format;
    u->line_wire[5] = u->line.parity;
    u->line_wire[6] = u->line.data_bits;
}

void sp_usb_cdc_init(sp_usb_cdc_t *u, const sp_usb_hal_t *hal, const uint8_t uid[12])
{
    static const char hex[] = "0123456789ABCDEF";
    unsigned i;
    memset(u, 0, sizeof *u);
    u->hal = *hal;
    u->line.dte_rate_bps = 115200u;
    u->line.data_bits = 8u;
    encode_line(u);
    for (i = 0; i < SP_USB_SERIAL_CHARS / 2u; i++) {
        uint8_t b = uid ? uid[i] : 0u;
        u->serial[2 * i] = hex[b >> 4];
        u->serial[2 * i + 1] = hex[b & 0xFu];
    }
    u->serial[SP_USB_SERIAL_CHARS] = '\0';
}

int sp_usb_cdc_is_open(const sp_usb_cdc_t *u)
{
    return u->configuration == 1u && (u->control_lines & CDC_DTR) != 0u;
}

/* ---- bulk IN: packetising -------------------------------------------------------------------- */
static void in_send(sp_usb_cdc_t *u, size_t n)
{
    u->in_busy = 1;
    u->in_last_len = n;
    u->diag.tx_packets++;
    u->diag.tx_bytes += (uint32_t)n;
    u->hal.ep_in(u->hal.ctx, 1, u->in_pkt, n);
}

/* start the next bulk packet if the endpoint is free: up to 64 bytes of the ring */
static void tx_kick(sp_usb_cdc_t *u)
{
    uint32_t avail, i;
    if (u->in_busy || u->halted_in || u->configuration != 1u) return;
    avail = tx_used(u);
    if (avail == 0u) return;
    if (avail > SP_USB_BULK_SIZE) avail = SP_USB_BULK_SIZE;
    for (i = 0; i < avail; i++) u->in_pkt[i] = u->tx[(u->tx_tail + i) & (SP_USB_TX_RING - 1u)];
    u->tx_tail += avail;
    in_send(u, avail);
}

static void tx_flush(sp_usb_cdc_t *u)
{
    u->diag.tx_flushed_bytes += tx_used(u);
    u->tx_tail = u->tx_head;
}

int sp_usb_cdc_write(sp_usb_cdc_t *u, const uint8_t *frame, size_t n)
{
    size_t i;
    if (!sp_usb_cdc_is_open(u)) {
        u->diag.tx_dropped_closed++;
        return 0;
    }
    if (n > SP_USB_TX_RING - tx_used(u)) {
        u->diag.tx_dropped_full++;
        return 0;
    }
    for (i = 0; i < n; i++) u->tx[(u->tx_head + i) & (SP_USB_TX_RING - 1u)] = frame[i];
    u->tx_head += (uint32_t)n;
    tx_kick(u);
    return 1;
}

/* ---- bulk OUT ------------------------------------------------------------------------------ */
static void out_arm_if_room(sp_usb_cdc_t *u)
{
    if (u->out_armed || u->halted_out || u->configuration != 1u) return;
    if (rx_free(u) < SP_USB_BULK_SIZE) return; /* NAK the host until the parser took bytes */
    u->out_armed = 1;
    u->hal.ep_out_arm(u->hal.ctx, 1);
}

size_t sp_usb_cdc_read(sp_usb_cdc_t *u, uint8_t *buf, size_t cap)
{
    size_t n = 0;
    while (n < cap && u->rx_tail != u->rx_head) buf[n++] = u->rx[u->rx_tail++ & (SP_USB_RX_RING - 1u)];
    out_arm_if_room(u);
    return n;
}

/* ---- SERIAL_STATE notification (PSTN 1.2 6.5.4) -------------------------------------------- */
static void notify_serial_state(sp_usb_cdc_t *u)
{
    uint16_t state = (u->control_lines & CDC_DTR) ? 0x0003u : 0u; /* bRxCarrier (DCD), bTxCarrier (DSR) */
    if (u->configuration != 1u || u->halted_notify) return;
    if (u->notify_busy) {
        u->notify_pending = 1;
        return;
    }
    u->notify_buf[0] = 0xA1u; /* device to host, class, interface */
    u->notify_buf[1] = CDC_NOTIFY_SERIAL_STATE;
    u->notify_buf[2] = 0;
    u->notify_buf[3] = 0;
    u->notify_buf[4] = CDC_IF_COMM;
    u->notify_buf[5] = 0;
    u->notify_buf[6] = 2;
    u->notify_buf[7] = 0;
    u->notify_buf[8] = LO(state);
    u->notify_buf[9] = HI(state);
    u->notify_busy = 1;
    u->notify_pending = 0;
    u->diag.notifications++;
    u->hal.ep_in(u->hal.ctx, 2, u->notify_buf, sizeof u->notify_buf);
}

/* ---- control transfers (USB 2.0 8.5.3, 9.3, 9.4) ------------------------------------------- */
static void ctrl_stall(sp_usb_cdc_t *u)
{
    u->diag.stalls++;
    u->ctrl = SP_USB_CTRL_IDLE;
    u->hal.ep0_stall(u->hal.ctx);
}

static void ctrl_status_in(sp_usb_cdc_t *u)
{
    u->ctrl = SP_USB_CTRL_STATUS_IN;
    u->hal.ep_in(u->hal.ctx, 0, NULL, 0);
}

static void ctrl_next_in(sp_usb_cdc_t *u)
{
    size_t n = u->ctrl_left < SP_USB_EP0_SIZE ? u->ctrl_left : SP_USB_EP0_SIZE;
    const uint8_t *p = u->ctrl_data;
    u->ctrl_data += n;
    u->ctrl_left -= n;
    u->hal.ep_in(u->hal.ctx, 0, p, n);
}

/* a data stage of min(len, wLength) bytes; a ZLP ends it when that is shorter than wLength and
 * a multiple of the packet size (USB 2.0 5.5.3: the host only sees the end from a short packet) */
static void ctrl_send(sp_usb_cdc_t *u, const uint8_t *data, size_t len, uint16_t w_length)
{
    size_t n = len < w_length ? len : w_length;
    u->ctrl = SP_USB_CTRL_DATA_IN;
    u->ctrl_data = data;
    u->ctrl_left = n;
    u->ctrl_zlp = (uint8_t)(n < w_length && n % SP_USB_EP0_SIZE == 0u);
    ctrl_next_in(u);
}

static int string_desc(sp_usb_cdc_t *u, uint8_t index, const uint8_t **data, size_t *len)
{
    const char *s;
    size_t i, n;
    if (index == 0u) {
        *data = lang_desc;
        *len = sizeof lang_desc;
        return 1;
    }
    if (index > 3u) return 0;
    s = index == 3u ? u->serial : strings[index - 1u];
    n = strlen(s);
    if (2u + 2u * n > sizeof u->ctrl_buf) return 0;
    u->ctrl_buf[0] = (uint8_t)(2u + 2u * n); /* USB 2.0 9.6.7: UNICODE (UTF-16LE) string */
    u->ctrl_buf[1] = DESC_STRING;
    for (i = 0; i < n; i++) {
        u->ctrl_buf[2 + 2 * i] = (uint8_t)s[i];
        u->ctrl_buf[3 + 2 * i] = 0;
    }
    *data = u->ctrl_buf;
    *len = 2u + 2u * n;
    return 1;
}

static uint8_t *halt_flag(sp_usb_cdc_t *u, uint16_t ep_addr)
{
    if (ep_addr == SP_USB_EP_DATA_IN) return &u->halted_in;
    if (ep_addr == SP_USB_EP_DATA_OUT) return &u->halted_out;
    if (ep_addr == SP_USB_EP_NOTIFY) return &u->halted_notify;
    return NULL;
}

static void set_configuration(sp_usb_cdc_t *u, uint8_t value)
{
    if (u->configuration == value) return;
    if (u->configuration == 1u) { /* leaving the configured state: endpoints off, stream dropped */
        u->hal.configure(u->hal.ctx, 0);
        tx_flush(u);
    }
    u->configuration = value;
    u->halted_in = u->halted_out = u->halted_notify = 0;
    u->in_busy = 0;
    u->notify_busy = 0;
    u->out_armed = 0;
    u->control_lines = 0;
    if (value == 1u) {
        u->hal.configure(u->hal.ctx, 1);
        out_arm_if_room(u);
    }
}

static void standard_request(sp_usb_cdc_t *u, uint8_t bm, uint8_t req, uint16_t w_value,
                             uint16_t w_index, uint16_t w_length)
{
    const uint8_t *d;
    size_t n;
    uint8_t recipient = bm & 0x1Fu, *flag;
    int in = (bm & 0x80u) != 0;
    switch (req) {
    case REQ_GET_DESCRIPTOR:
        if (!in || recipient != 0u || w_length == 0u) break;
        if ((w_value >> 8) == DESC_DEVICE && (w_value & 0xFFu) == 0u) {
            ctrl_send(u, sp_usb_device_desc, sizeof sp_usb_device_desc, w_length);
            return;
        }
        if ((w_value >> 8) == DESC_CONFIGURATION && (w_value & 0xFFu) == 0u) {
            ctrl_send(u, sp_usb_config_desc, sizeof sp_usb_config_desc, w_length);
            return;
        }
        if ((w_value >> 8) == DESC_STRING && string_desc(u, (uint8_t)(w_value & 0xFFu), &d, &n)) {
            ctrl_send(u, d, n, w_length);
            return;
        }
        break; /* device_qualifier etc.: a full-speed-only device answers a request error (9.6.2) */
    case REQ_SET_ADDRESS:
        if (in || recipient != 0u || w_value > 127u || w_index != 0u || w_length != 0u ||
            u->configuration != 0u)
            break;
        u->address = (uint8_t)w_value;
        u->hal.set_address(u->hal.ctx, u->address);
        ctrl_status_in(u);
        return;
    case REQ_GET_CONFIGURATION:
        if (!in || recipient != 0u || w_length != 1u) break;
        ctrl_send(u, &u->configuration, 1, w_length);
        return;
    case REQ_SET_CONFIGURATION:
        if (in || recipient != 0u || w_value > 1u || w_length != 0u || u->address == 0u) break;
        set_configuration(u, (uint8_t)w_value);
        ctrl_status_in(u);
        return;
    case REQ_GET_STATUS:
        if (!in || w_length != 2u) break;
        if (recipient == 0u || (recipient == 1u && u->configuration == 1u && w_index <= CDC_IF_DATA)) {
            ctrl_send(u, zero2, 2, w_length); /* bus powered, no remote wake-up */
            return;
        }
        if (recipient == 2u) {
            if ((w_index & 0x7Fu) == 0u) {
                ctrl_send(u, zero2, 2, w_length);
                return;
            }
            flag = halt_flag(u, w_index);
            if (flag == NULL || u->configuration != 1u) break;
            u->ctrl_buf[0] = *flag;
            u->ctrl_buf[1] = 0;
            ctrl_send(u, u->ctrl_buf, 2, w_length);
            return;
        }
        break;
    case REQ_CLEAR_FEATURE:
    case REQ_SET_FEATURE:
        if (in || recipient != 2u || w_value != FEATURE_ENDPOINT_HALT || w_length != 0u) break;
        flag = halt_flag(u, w_index);
        if (flag == NULL || u->configuration != 1u) break;
        *flag = (uint8_t)(req == REQ_SET_FEATURE);
        /* halting an IN endpoint drops the packet in the core (the HAL flushes its FIFO), so
         * nothing completes later; OUT: the core NAKs/stalls, arming starts again on clear */
        u->hal.ep_halt(u->hal.ctx, (uint8_t)w_index, *flag);
        if (w_index == SP_USB_EP_DATA_IN) {
            u->in_busy = 0;
            u->in_last_len = 0;
        } else if (w_index == SP_USB_EP_NOTIFY) {
            u->notify_busy = 0;
        } else {
            u->out_armed = 0;
        }
        if (req == REQ_CLEAR_FEATURE) { /* the endpoint carries on */
            if (w_index == SP_USB_EP_DATA_IN) tx_kick(u);
            else if (w_index == SP_USB_EP_DATA_OUT) out_arm_if_room(u);
        }
        ctrl_status_in(u);
        return;
    case REQ_GET_INTERFACE:
        if (!in || recipient != 1u || w_length != 1u || u->configuration != 1u || w_index > CDC_IF_DATA)
            break;
        ctrl_send(u, zero2, 1, w_length); /* alternate setting 0 */
        return;
    case REQ_SET_INTERFACE:
        if (in || recipient != 1u || u->configuration != 1u || w_index > CDC_IF_DATA || w_value != 0u)
            break;
        ctrl_status_in(u);
        return;
    default:
        break;
    }
    ctrl_stall(u);
}

static int line_coding_valid(const uint8_t *w)
{
    uint32_t rate = (uint32_t)w[0] | ((uint32_t)w[1] << 8) | ((uint32_t)w[2] << 16) |
                    ((uint32_t)w[3] << 24);
    return rate > 0u && w[4] <= 2u && w[5] <= 4u &&
           (w[6] == 5u || w[6] == 6u || w[6] == 7u || w[6] == 8u || w[6] == 16u);
}

static void class_request(sp_usb_cdc_t *u, uint8_t bm, uint8_t req, uint16_t w_value,
                          uint16_t w_index, uint16_t w_length)
{
    uint16_t before;
    if ((bm & 0x1Fu) != 1u || w_index != CDC_IF_COMM || u->configuration != 1u) {
        ctrl_stall(u);
        return;
    }
    switch (req) {
    case CDC_SET_LINE_CODING:
        if ((bm & 0x80u) || w_length != 7u) break;
        u->ctrl = SP_USB_CTRL_DATA_OUT;
        u->ctrl_out_len = 7u;
        u->ctrl_out_got = 0u;
        return;
    case CDC_GET_LINE_CODING:
        if (!(bm & 0x80u) || w_length == 0u) break;
        ctrl_send(u, u->line_wire, sizeof u->line_wire, w_length);
        return;
    case CDC_SET_CONTROL_LINE_STATE:
        if ((bm & 0x80u) || w_length != 0u) break;
        before = u->control_lines;
        u->control_lines = w_value & 0x3u;
        if ((before ^ u->control_lines) & CDC_DTR) {
            if (!(u->control_lines & CDC_DTR)) tx_flush(u); /* port closed: drop, do not hold */
            notify_serial_state(u);
        }
        ctrl_status_in(u);
        return;
    default:
        break; /* SEND_BREAK etc.: not offered in bmCapabilities */
    }
    ctrl_stall(u);
}

void sp_usb_on_setup(sp_usb_cdc_t *u, const uint8_t setup[8])
{
    uint8_t bm = setup[0], req = setup[1];
    uint16_t w_value = (uint16_t)(setup[2] | (setup[3] << 8));
    uint16_t w_index = (uint16_t)(setup[4] | (setup[5] << 8));
    uint16_t w_length = (uint16_t)(setup[6] | (setup[7] << 8));
    u->diag.setups++;
    memcpy(u->setup, setup, 8);
    u->ctrl = SP_USB_CTRL_IDLE; /* a SETUP ends any control transfer in progress (8.5.3) */
    switch ((bm >> 5) & 3u) {
    case 0:
        standard_request(u, bm, req, w_value, w_index, w_length);
        break;
    case 1:
        class_request(u, bm, req, w_value, w_index, w_length);
        break;
    default:
        ctrl_stall(u); /* vendor / reserved */
        break;
    }
}

void sp_usb_on_out(sp_usb_cdc_t *u, uint8_t ep, const uint8_t *data, size_t n)
{
    size_t i;
    if (ep == 0u) {
        if (u->ctrl == SP_USB_CTRL_DATA_OUT) {
            for (i = 0; i < n && u->ctrl_out_got < u->ctrl_out_len; i++)
                u->ctrl_buf[u->ctrl_out_got++] = data[i];
            if (u->ctrl_out_got < u->ctrl_out_len && n == SP_USB_EP0_SIZE) return; /* more */
            if (u->ctrl_out_got != 7u || !line_coding_valid(u->ctrl_buf)) {
                ctrl_stall(u); /* bad or short line coding: the old one stays */
                return;
            }
            u->line.dte_rate_bps = (uint32_t)u->ctrl_buf[0] | ((uint32_t)u->ctrl_buf[1] << 8) |
                                   ((uint32_t)u->ctrl_buf[2] << 16) | ((uint32_t)u->ctrl_buf[3] << 24);
            u->line.char_format = u->ctrl_buf[4];
            u->line.parity = u->ctrl_buf[5];
            u->line.data_bits = u->ctrl_buf[6];
            encode_line(u);
            ctrl_status_in(u);
        } else if (u->ctrl == SP_USB_CTRL_STATUS_OUT && n == 0u) {
            u->ctrl = SP_USB_CTRL_IDLE;
        }
        return;
    }
    if (ep != 1u) return;
    u->out_armed = 0;
    for (i = 0; i < n; i++) {
        if (rx_free(u) == 0u) {
            u->diag.rx_overflow_bytes += (uint32_t)(n - i);
            break;
        }
        u->rx[u->rx_head++ & (SP_USB_RX_RING - 1u)] = data[i];
        u->diag.rx_bytes++;
    }
    out_arm_if_room(u);
}

void sp_usb_on_in_complete(sp_usb_cdc_t *u, uint8_t ep)
{
    if (ep == 0u) {
        if (u->ctrl == SP_USB_CTRL_DATA_IN) {
            if (u->ctrl_left > 0u) {
                ctrl_next_in(u);
            } else if (u->ctrl_zlp) {
                u->ctrl_zlp = 0;
                u->hal.ep_in(u->hal.ctx, 0, NULL, 0);
            } else {
                u->ctrl = SP_USB_CTRL_STATUS_OUT;
            }
        } else if (u->ctrl == SP_USB_CTRL_STATUS_IN) {
            u->ctrl = SP_USB_CTRL_IDLE;
        }
        return;
    }
    if (ep == 1u) {
        u->in_busy = 0;
        if (tx_used(u) == 0u && u->in_last_len == SP_USB_BULK_SIZE) {
            u->diag.tx_zlps++; /* the transfer ended on a packet boundary: end it (5.8.3) */
            in_send(u, 0);
            return;
        }
        tx_kick(u);
        return;
    }
    if (ep == 2u) {
        u->notify_busy = 0;
        if (u->notify_pending) notify_serial_state(u);
    }
}

void sp_usb_on_bus_reset(sp_usb_cdc_t *u)
{
    u->diag.bus_resets++;
    if (u->configuration == 1u) u->hal.configure(u->hal.ctx, 0);
    tx_flush(u);
    u->address = 0;
    u->configuration = 0;
    u->control_lines = 0;
    u->halted_in = u->halted_out = u->halted_notify = 0;
    u->in_busy = 0;
    u->in_last_len = 0;
    u->notify_busy = 0;
    u->notify_pending = 0;
    u->out_armed = 0;
    u->ctrl = SP_USB_CTRL_IDLE;
}
