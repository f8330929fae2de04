/* test_usb_cdc.c - the portable USB-CDC device (drivers/sp_usb_cdc) against a scripted host:
 * enumeration as a host does it (USB 2.0 9.1.2), the descriptors byte by byte and parsed, the
 * CDC class requests (PSTN 1.2 6.3), the board stream split into 64-byte bulk packets and
 * reassembled, the ZLP rule, the closed-port policy, and host commands into the board decoder.
 * The "core" here holds one IN packet per endpoint until the host takes it, as the OTG core's
 * FIFO does; a second packet queued on a busy endpoint is an error the tests check for. */
#include <string.h>

#include "sp_board.h"
#include "sp_test.h"
#include "sp_usb_cdc.h"

typedef struct {
    int pending[3];             /* an IN packet is in the core, per endpoint */
    uint8_t in_data[3][64];
    size_t in_len[3];
    int double_queue;           /* ep_in on an endpoint whose packet was not taken */
    int oversize;               /* ep_in with more than the max packet */
    int stalled;
    int address;
    int configured;
    int out_arms;
    int halts[3];
} model_t;

static model_t hw;
static sp_usb_cdc_t dev; /* 5 kB: static, not on the M7 test stack */

static void m_ep_in(void *ctx, uint8_t ep, const uint8_t *data, size_t n)
{
    size_t max = ep == 2 ? SP_USB_NOTIFY_SIZE : 64u;
    (void)ctx;
    if (hw.pending[ep]) hw.double_queue++;
    if (n > max) {
        hw.oversize++;
        return;
    }
    if (n) memcpy(hw.in_data[ep], data, n);
    hw.in_len[ep] = n;
    hw.pending[ep] = 1;
}
static void m_out_arm(void *ctx, uint8_t ep) { (void)ctx; (void)ep; hw.out_arms++; }
static void m_stall(void *ctx) { (void)ctx; hw.stalled = 1; }
static void m_halt(void *ctx, uint8_t ep_addr, int halt) { (void)ctx; hw.halts[ep_addr & 3u] = halt; }
static void m_address(void *ctx, uint8_t a) { (void)ctx; hw.address = a; }
static void m_configure(void *ctx, int on)
{
    (void)ctx;
    hw.configured = on;
    if (!on) hw.pending[1] = hw.pending[2] = 0; /* the TX FIFOs are flushed */
}

static const uint8_t UID[12] = {0x12, 0x34, 0x56, 0x78, 0x9A, 0xBC, 0xDE, 0xF0, 0x01, 0x02, 0x03, 0x04};

static void boot(void)
{
    sp_usb_hal_t hal = {m_ep_in, m_out_arm, m_stall, m_halt, m_address, m_configure, NULL};
    memset(&hw, 0, sizeof hw);
    hw.address = -1;
    sp_usb_cdc_init(&dev, &hal, UID);
    sp_usb_on_bus_reset(&dev);
}

/* the host takes the IN packet of ep (an IN token the device answers with data); -1: NAK */
static int take_in(uint8_t ep, uint8_t *buf)
{
    size_t n;
    if (!hw.pending[ep]) return -1;
    n = hw.in_len[ep];
    if (buf && n) memcpy(buf, hw.in_data[ep], n);
    hw.pending[ep] = 0;
    sp_usb_on_in_complete(&dev, ep);
    return (int)n;
}

static void setup_pkt(uint8_t *s, uint8_t bm, uint8_t req, uint16_t value, uint16_t index, uint16_t length)
{
    s[0] = bm;
    s[1] = req;
    s[2] = (uint8_t)value;
    s[3] = (uint8_t)(value >> 8);
    s[4] = (uint8_t)index;
    s[5] = (uint8_t)(index >> 8);
    s[6] = (uint8_t)length;
    s[7] = (uint8_t)(length >> 8);
}

/* control read as a host does it: data stage until wLength bytes or a short packet, then the
 * zero-length OUT status. Returns the bytes read, -1 on a stall, -2 on a protocol fault (a
 * packet left over after the data stage, or the device not back to idle). */
static int ctrl_read(uint8_t bm, uint8_t req, uint16_t value, uint16_t index, uint16_t length,
                     uint8_t *buf, int *packets)
{
    uint8_t s[8];
    int total = 0, n;
    setup_pkt(s, bm, req, value, index, length);
    hw.stalled = 0;
    *packets = 0;
    sp_usb_on_setup(&dev, s);
    if (hw.stalled) return -1;
    while (total < length) {
        n = take_in(0, buf + total);
        if (n < 0) return -2; /* device NAKs forever */
        (*packets)++;
        total += n;
        if (n < 64) break;
    }
    if (hw.pending[0]) return -2; /* e.g. a ZLP after exactly wLength bytes */
    sp_usb_on_out(&dev, 0, NULL, 0);
    if (dev.ctrl != SP_USB_CTRL_IDLE) return -2;
    return total;
}

/* control write (no data or `data`): returns 0, -1 on a stall, -2 if no status ZLP */
static int ctrl_write(uint8_t bm, uint8_t req, uint16_t value, uint16_t index, const uint8_t *data,
                      uint16_t length)
{
    uint8_t s[8];
    setup_pkt(s, bm, req, value, index, length);
    hw.stalled = 0;
    sp_usb_on_setup(&dev, s);
    if (length) {
        if (hw.stalled) return -1;
        sp_usb_on_out(&dev, 0, data, length);
    }
    if (hw.stalled) return -1;
    if (take_in(0, NULL) != 0) return -2;
    return dev.ctrl == SP_USB_CTRL_IDLE ? 0 : -2;
}

static int enumerate(void)
{
    uint8_t buf[256];
    int p;
    boot();
    if (ctrl_read(0x80, 6, 0x0100, 0, 64, buf, &p) != 18) return 1;
    sp_usb_on_bus_reset(&dev);
    if (ctrl_write(0x00, 5, 7, 0, NULL, 0) != 0) return 2;
    if (ctrl_read(0x80, 6, 0x0200, 0, 255, buf, &p) != 67) return 3;
    if (ctrl_write(0x00, 9, 1, 0, NULL, 0) != 0) return 4;
    return 0;
}

static int open_port(void)
{
    if (enumerate() != 0) return 1;
    if (ctrl_write(0x21, 0x22, 0x0003, 0, NULL, 0) != 0) return 2;
    return take_in(2, NULL) == 10 ? 0 : 3;
}

/* ---- descriptors ----------------------------------------------------------------------------- */

/* written out by hand from USB 2.0 Table 9-8 / 9-10 / 9-12 / 9-13, CDC 1.2 Tables 15/16 and
 * PSTN 1.2 Tables 3/4 (not copied from the driver) */
static const uint8_t EXPECT_DEVICE[18] = {0x12, 0x01, 0x00, 0x02, 0x02, 0x00, 0x00, 0x40, 0x09,
                                          0x12, 0x01, 0x00, 0x00, 0x01, 0x01, 0x02, 0x03, 0x01};
static const uint8_t EXPECT_CONFIG[67] = {
    0x09, 0x02, 0x43, 0x00, 0x02, 0x01, 0x00, 0x80, 0x32,
    0x09, 0x04, 0x00, 0x00, 0x01, 0x02, 0x02, 0x00, 0x00,
    0x05, 0x24, 0x00, 0x20, 0x01,
    0x05, 0x24, 0x01, 0x00, 0x01,
    0x04, 0x24, 0x02, 0x02,
    0x05, 0x24, 0x06, 0x00, 0x01,
    0x07, 0x05, 0x82, 0x03, 0x10, 0x00, 0x10,
    0x09, 0x04, 0x01, 0x00, 0x02, 0x0A, 0x00, 0x00, 0x00,
    0x07, 0x05, 0x01, 0x02, 0x40, 0x00, 0x00,
    0x07, 0x05, 0x81, 0x02, 0x40, 0x00, 0x00};

SP_TEST(test_descriptors_byte_exact)
{
    SP_CHECK_INT(sizeof sp_usb_device_desc, sizeof EXPECT_DEVICE);
    SP_CHECK_BYTES(sp_usb_device_desc, EXPECT_DEVICE, sizeof EXPECT_DEVICE);
    SP_CHECK_INT(sizeof sp_usb_config_desc, sizeof EXPECT_CONFIG);
    SP_CHECK_BYTES(sp_usb_config_desc, EXPECT_CONFIG, sizeof EXPECT_CONFIG);
}

/* walk the configuration descriptor as a host parser does: lengths chain to wTotalLength,
 * bNumInterfaces and every bNumEndpoints match what follows, the CDC functional descriptors
 * are in the communication interface and the union names interfaces that exist */
SP_TEST(test_config_descriptor_parses_consistently)
{
    const uint8_t *d = sp_usb_config_desc;
    size_t off, total = (size_t)(d[2] | (d[3] << 8));
    int interfaces = 0, ep_expected = 0, ep_seen = 0, cur_if = -1, cur_class = -1;
    int header = 0, callmgmt = 0, acm = 0, union_ok = 0, bulk_in = 0, bulk_out = 0, intr_in = 0;
    uint8_t ep_addrs[8];
    int n_ep = 0, i;
    SP_CHECK_INT(d[0], 9);
    SP_CHECK_INT(d[1], 2);
    SP_CHECK_INT(total, sizeof sp_usb_config_desc);
    for (off = 0; off < total;) {
        const uint8_t *x = d + off;
        SP_CHECK(x[0] >= 2 && off + x[0] <= total);
        if (x[1] == 2) { /* the configuration itself, first and once */
            SP_CHECK_INT(off, 0);
        } else if (x[1] == 4) { /* interface */
            SP_CHECK_INT(x[0], 9);
            SP_CHECK_INT(ep_seen, ep_expected); /* the previous interface had all its endpoints */
            interfaces++;
            cur_if = x[2];
            cur_class = x[5];
            ep_expected = x[4];
            ep_seen = 0;
        } else if (x[1] == 5) { /* endpoint */
            SP_CHECK_INT(x[0], 7);
            SP_CHECK(cur_if >= 0);
            ep_seen++;
            for (i = 0; i < n_ep; i++) SP_CHECK(ep_addrs[i] != x[2]); /* unique addresses */
            ep_addrs[n_ep++] = x[2];
            SP_CHECK((x[4] | (x[5] << 8)) <= 64); /* full speed */
            if (x[3] == 2 && (x[2] & 0x80)) bulk_in = cur_class == 0x0A;
            if (x[3] == 2 && !(x[2] & 0x80)) bulk_out = cur_class == 0x0A;
            if (x[3] == 3 && (x[2] & 0x80)) intr_in = cur_class == 0x02 && x[6] > 0;
        } else if (x[1] == 0x24) { /* CS_INTERFACE */
            SP_CHECK_INT(cur_class, 0x02);
            if (x[2] == 0x00) header = x[0] == 5 && x[3] == 0x20 && x[4] == 0x01;
            if (x[2] == 0x01) callmgmt = x[0] == 5;
            if (x[2] == 0x02) acm = x[0] == 4 && (x[3] & 0x02);
            if (x[2] == 0x06) union_ok = x[0] == 5 && x[3] == 0 && x[4] == 1;
        } else {
            SP_CHECK(0); /* nothing else belongs in this configuration */
        }
        off += x[0];
    }
    SP_CHECK_INT(off, total);
    SP_CHECK_INT(ep_seen, ep_expected);
    SP_CHECK_INT(interfaces, d[4]);
    SP_CHECK(header && callmgmt && acm && union_ok);
    SP_CHECK(bulk_in && bulk_out && intr_in);
    SP_CHECK_INT(sp_usb_device_desc[0], sizeof sp_usb_device_desc);
    SP_CHECK_INT(sp_usb_device_desc[7], 64);
    SP_CHECK_INT(sp_usb_device_desc[17], 1);
}

/* ---- enumeration ----------------------------------------------------------------------------- */

SP_TEST(test_enumeration_as_a_host_does_it)
{
    uint8_t buf[256];
    static const char product[] = "Smart Prism board", serial[] = "123456789ABCDEF001020304";
    int p, i, n;
    boot();
    /* a first GET_DESCRIPTOR(device) with wLength 64 at address 0 (as Windows does): 18 bytes */
    SP_CHECK_INT(ctrl_read(0x80, 6, 0x0100, 0, 64, buf, &p), 18);
    SP_CHECK_BYTES(buf, EXPECT_DEVICE, 18);
    sp_usb_on_bus_reset(&dev);
    SP_CHECK_INT(ctrl_write(0x00, 5, 42, 0, NULL, 0), 0);
    SP_CHECK_INT(hw.address, 42);
    SP_CHECK_INT(ctrl_read(0x80, 6, 0x0100, 0, 18, buf, &p), 18);
    /* configuration: the 9-byte head first, then wTotalLength */
    SP_CHECK_INT(ctrl_read(0x80, 6, 0x0200, 0, 9, buf, &p), 9);
    SP_CHECK_INT(buf[2] | (buf[3] << 8), 67);
    SP_CHECK_INT(ctrl_read(0x80, 6, 0x0200, 0, 67, buf, &p), 67);
    SP_CHECK_INT(p, 2); /* 64 + 3 */
    SP_CHECK_BYTES(buf, EXPECT_CONFIG, 67);
    SP_CHECK_INT(ctrl_read(0x80, 6, 0x0200, 0, 255, buf, &p), 67); /* Linux asks for more */
    /* wLength 64: exactly one full packet ends the data stage, no ZLP after it (USB 2.0 8.5.3.2:
     * the data stage is complete when wLength bytes arrived) */
    SP_CHECK_INT(ctrl_read(0x80, 6, 0x0200, 0, 64, buf, &p), 64);
    SP_CHECK_INT(p, 1);
    /* strings: LANGID list, product, serial number from the UID */
    SP_CHECK_INT(ctrl_read(0x80, 6, 0x0300, 0, 255, buf, &p), 4);
    SP_CHECK(buf[0] == 4 && buf[1] == 3 && buf[2] == 0x09 && buf[3] == 0x04);
    n = ctrl_read(0x80, 6, 0x0302, 0x0409, 255, buf, &p);
    SP_CHECK_INT(n, 2 + 2 * (int)strlen(product));
    SP_CHECK(buf[0] == n && buf[1] == 3);
    for (i = 0; product[i]; i++) SP_CHECK(buf[2 + 2 * i] == (uint8_t)product[i] && buf[3 + 2 * i] == 0);
    n = ctrl_read(0x80, 6, 0x0303, 0x0409, 255, buf, &p);
    SP_CHECK_INT(n, 2 + 2 * 24);
    for (i = 0; i < 24; i++) SP_CHECK(buf[2 + 2 * i] == (uint8_t)serial[i]);
    SP_CHECK_INT(ctrl_read(0x80, 6, 0x0304, 0x0409, 255, buf, &p), -1); /* no string 4 */
    /* configure */
    SP_CHECK_INT(ctrl_read(0x80, 8, 0, 0, 1, buf, &p), 1);
    SP_CHECK_INT(buf[0], 0);
    SP_CHECK_INT(ctrl_write(0x00, 9, 1, 0, NULL, 0), 0);
    SP_CHECK_INT(hw.configured, 1);
    SP_CHECK_INT(hw.out_arms, 1); /* bulk OUT ready for commands */
    SP_CHECK_INT(ctrl_read(0x80, 8, 0, 0, 1, buf, &p), 1);
    SP_CHECK_INT(buf[0], 1);
    SP_CHECK_INT(ctrl_read(0x81, 0x0A, 0, 1, 1, buf, &p), 1); /* GET_INTERFACE: alt 0 */
    SP_CHECK_INT(buf[0], 0);
    SP_CHECK_INT(ctrl_read(0x80, 0, 0, 0, 2, buf, &p), 2); /* GET_STATUS device */
    SP_CHECK(buf[0] == 0 && buf[1] == 0);
    SP_CHECK_INT(hw.double_queue + hw.oversize, 0);
    SP_CHECK_INT(dev.diag.stalls, 1); /* only string 4 */
}

SP_TEST(test_line_coding_and_dtr)
{
    static const uint8_t coding[7] = {0x00, 0x10, 0x0E, 0x00, 0, 0, 8}; /* 921600 8N1 */
    static const uint8_t bad[7] = {0x00, 0x10, 0x0E, 0x00, 0, 0, 9};    /* 9 data bits */
    uint8_t buf[16], note[16];
    int p;
    SP_CHECK_INT(enumerate(), 0);
    SP_CHECK_INT(ctrl_read(0xA1, 0x21, 0, 0, 7, buf, &p), 7); /* default 115200 8N1 */
    SP_CHECK(buf[0] == 0x00 && buf[1] == 0xC2 && buf[2] == 0x01 && buf[3] == 0 && buf[6] == 8);
    SP_CHECK_INT(ctrl_write(0x21, 0x20, 0, 0, coding, 7), 0);
    SP_CHECK_INT(ctrl_read(0xA1, 0x21, 0, 0, 7, buf, &p), 7);
    SP_CHECK_BYTES(buf, coding, 7);
    SP_CHECK_INT(dev.line.dte_rate_bps, 921600);
    /* a bad line coding is refused with a stall and the old one stays */
    SP_CHECK_INT(ctrl_write(0x21, 0x20, 0, 0, bad, 7), -1);
    SP_CHECK_INT(ctrl_read(0xA1, 0x21, 0, 0, 7, buf, &p), 7);
    SP_CHECK_BYTES(buf, coding, 7);
    /* DTR up: the port is open, SERIAL_STATE (DCD | DSR) on the interrupt endpoint */
    SP_CHECK(!sp_usb_cdc_is_open(&dev));
    SP_CHECK_INT(ctrl_write(0x21, 0x22, 0x0001, 0, NULL, 0), 0);
    SP_CHECK(sp_usb_cdc_is_open(&dev));
    SP_CHECK_INT(take_in(2, note), 10);
    {
        static const uint8_t expect[10] = {0xA1, 0x20, 0, 0, 0, 0, 2, 0, 0x03, 0x00};
        SP_CHECK_BYTES(note, expect, 10);
    }
    SP_CHECK_INT(ctrl_write(0x21, 0x22, 0x0000, 0, NULL, 0), 0);
    SP_CHECK(!sp_usb_cdc_is_open(&dev));
    SP_CHECK_INT(take_in(2, note), 10);
    SP_CHECK_INT(note[8], 0);
    /* class requests to the data interface and unknown ones stall (SEND_BREAK not offered) */
    SP_CHECK_INT(ctrl_write(0x21, 0x22, 0x0001, 1, NULL, 0), -1);
    SP_CHECK_INT(ctrl_write(0x21, 0x23, 0x0000, 0, NULL, 0), -1);
}

SP_TEST(test_bad_requests_stall_and_recover)
{
    uint8_t buf[64];
    int p;
    SP_CHECK_INT(enumerate(), 0);
    SP_CHECK_INT(ctrl_read(0x80, 6, 0x0600, 0, 10, buf, &p), -1); /* device_qualifier: FS only */
    SP_CHECK_INT(ctrl_read(0x80, 6, 0x0700, 0, 9, buf, &p), -1);  /* other_speed */
    SP_CHECK_INT(ctrl_write(0x00, 9, 2, 0, NULL, 0), -1);          /* no configuration 2 */
    SP_CHECK_INT(dev.configuration, 1);                              /* untouched */
    SP_CHECK_INT(ctrl_write(0x40, 0x01, 0, 0, NULL, 0), -1);       /* vendor request */
    SP_CHECK_INT(ctrl_write(0x00, 5, 200, 0, NULL, 0), -1);        /* address > 127 */
    /* after every stall the next SETUP works */
    SP_CHECK_INT(ctrl_read(0x80, 6, 0x0100, 0, 18, buf, &p), 18);
    /* endpoint halt: SET_FEATURE / GET_STATUS / CLEAR_FEATURE on bulk IN */
    SP_CHECK_INT(ctrl_write(0x02, 3, 0, 0x81, NULL, 0), 0);
    SP_CHECK_INT(hw.halts[1], 1);
    SP_CHECK_INT(ctrl_read(0x82, 0, 0, 0x81, 2, buf, &p), 2);
    SP_CHECK_INT(buf[0], 1);
    SP_CHECK_INT(ctrl_write(0x02, 1, 0, 0x81, NULL, 0), 0);
    SP_CHECK_INT(hw.halts[1], 0);
    SP_CHECK_INT(ctrl_write(0x02, 1, 0, 0x83, NULL, 0), -1); /* no such endpoint */
    /* a halt while a packet is in the core: the HAL drops it, the stream goes on after the clear */
    SP_CHECK_INT(ctrl_write(0x21, 0x22, 0x0001, 0, NULL, 0), 0);
    {
        uint8_t data[100];
        memset(data, 0x5A, sizeof data);
        SP_CHECK_INT(sp_usb_cdc_write(&dev, data, sizeof data), 1);
        SP_CHECK(hw.pending[1]);
        SP_CHECK_INT(ctrl_write(0x02, 3, 0, 0x81, NULL, 0), 0);
        hw.pending[1] = 0; /* the core flushed its FIFO: no completion comes */
        SP_CHECK_INT(ctrl_write(0x02, 1, 0, 0x81, NULL, 0), 0);
        SP_CHECK(hw.pending[1] && hw.in_len[1] == 36); /* the rest of the frame */
        SP_CHECK_INT(take_in(1, NULL), 36);
        SP_CHECK_INT(hw.double_queue, 0);
    }
    /* interface requests: GET_STATUS, SET_INTERFACE alt 0 only */
    SP_CHECK_INT(ctrl_read(0x81, 0, 0, 1, 2, buf, &p), 2);
    SP_CHECK_INT(ctrl_write(0x01, 0x0B, 0, 1, NULL, 0), 0);
    SP_CHECK_INT(ctrl_write(0x01, 0x0B, 1, 1, NULL, 0), -1);
    /* SET_CONFIGURATION 0: endpoints off, the port closed, the ring flushed */
    {
        uint8_t data[100];
        memset(data, 0x11, sizeof data);
        SP_CHECK_INT(sp_usb_cdc_write(&dev, data, sizeof data), 1); /* 64 into the core, 36 queued */
        SP_CHECK_INT(ctrl_write(0x00, 9, 0, 0, NULL, 0), 0);
        SP_CHECK_INT(hw.configured, 0);
        SP_CHECK(!sp_usb_cdc_is_open(&dev));
        SP_CHECK_INT(dev.tx_head - dev.tx_tail, 0);
        SP_CHECK_INT(ctrl_read(0x80, 8, 0, 0, 1, buf, &p), 1);
        SP_CHECK_INT(buf[0], 0);
        SP_CHECK_INT(ctrl_write(0x00, 9, 1, 0, NULL, 0), 0);
        SP_CHECK_INT(hw.configured, 1);
    }
    /* a bus reset returns to the default state, endpoints off */
    sp_usb_on_bus_reset(&dev);
    SP_CHECK_INT(hw.configured, 0);
    SP_CHECK_INT(dev.configuration, 0);
    SP_CHECK_INT(dev.address, 0);
    SP_CHECK_INT(ctrl_write(0x00, 9, 1, 0, NULL, 0), -1); /* not from the default state */
}

/* ---- bulk IN: the board stream ----------------------------------------------------------- */

/* the host reads bulk IN until the device NAKs; returns the bytes, packet lengths in lens */
static size_t drain(uint8_t *out, size_t cap, int *lens, int *n_pkts)
{
    size_t total = 0;
    int n;
    uint8_t pkt[64];
    *n_pkts = 0;
    while ((n = take_in(1, pkt)) >= 0) {
        if (total + (size_t)n <= cap) memcpy(out + total, pkt, (size_t)n);
        total += (size_t)n;
        lens[(*n_pkts)++] = n;
    }
    return total;
}

SP_TEST(test_board_stream_split_and_reassembled)
{
    static uint8_t wire[3 * SP_BOARD_MAX_WIRE_FRAME], got[3 * SP_BOARD_MAX_WIRE_FRAME];
    static sp_board_msg_t m, out;
    static sp_board_decoder_t dec;
    size_t n1, n2, n3, total, off, used;
    int lens[64], n_pkts, i, frames = 0;
    SP_CHECK_INT(open_port(), 0);
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_RTS_LINE;
    m.u.rts_line.t_start_us = 123456789u;
    m.u.rts_line.duration_us = 2700;
    m.u.rts_line.line_len = 200;
    for (i = 0; i < 200; i++) m.u.rts_line.line[i] = (uint8_t)(' ' + i % 90);
    SP_CHECK_INT(sp_board_encode(&m, 7, wire, sizeof wire, &n1), SP_OK);
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_POI;
    m.u.poi.t_us = 5000000u;
    m.u.poi.x_n_raw = -123456789;
    m.u.poi.quality = 4;
    SP_CHECK_INT(sp_board_encode(&m, 8, wire + n1, sizeof wire - n1, &n2), SP_OK);
    m.u.poi.t_us += 10000u;
    SP_CHECK_INT(sp_board_encode(&m, 9, wire + n1 + n2, sizeof wire - n1 - n2, &n3), SP_OK);
    SP_CHECK(n1 > 192 && n2 > 64);
    /* the app writes whole frames; the host reads in between, as it would */
    SP_CHECK_INT(sp_usb_cdc_write(&dev, wire, n1), 1);
    SP_CHECK_INT(sp_usb_cdc_write(&dev, wire + n1, n2), 1);
    total = drain(got, sizeof got, lens, &n_pkts);
    SP_CHECK_INT(sp_usb_cdc_write(&dev, wire + n1 + n2, n3), 1);
    total += drain(got + total, sizeof got - total, lens + n_pkts, &i);
    n_pkts += i;
    SP_CHECK_INT(total, n1 + n2 + n3);
    SP_CHECK_BYTES(got, wire, total);
    for (i = 0; i < n_pkts; i++) SP_CHECK(lens[i] <= 64);
    SP_CHECK(n_pkts >= 5);
    SP_CHECK_INT(hw.double_queue + hw.oversize, 0);
    /* and they decode as the three frames */
    sp_board_decoder_init(&dec);
    for (off = 0; off < total; off += used)
        if (sp_board_decoder_feed(&dec, got + off, total - off, &used, &out)) frames++;
    SP_CHECK_INT(frames, 3);
    SP_CHECK_INT(dec.counters.crc_errors + dec.counters.cobs_errors, 0);
    SP_CHECK_INT(dev.diag.tx_bytes, total);
}

SP_TEST(test_zlp_when_a_transfer_ends_on_a_packet_boundary)
{
    uint8_t data[200], got[256];
    int lens[16], n_pkts;
    memset(data, 0x55, sizeof data);
    SP_CHECK_INT(open_port(), 0);
    /* 128 bytes: 64, 64, then a zero-length packet ends the transfer */
    SP_CHECK_INT(sp_usb_cdc_write(&dev, data, 128), 1);
    SP_CHECK_INT(drain(got, sizeof got, lens, &n_pkts), 128);
    SP_CHECK_INT(n_pkts, 3);
    SP_CHECK(lens[0] == 64 && lens[1] == 64 && lens[2] == 0);
    SP_CHECK_INT(dev.diag.tx_zlps, 1);
    /* 130 bytes: 64, 64, 2 - the short packet ends it, no ZLP */
    SP_CHECK_INT(sp_usb_cdc_write(&dev, data, 130), 1);
    SP_CHECK_INT(drain(got, sizeof got, lens, &n_pkts), 130);
    SP_CHECK_INT(n_pkts, 3);
    SP_CHECK(lens[0] == 64 && lens[1] == 64 && lens[2] == 2);
    SP_CHECK_INT(dev.diag.tx_zlps, 1);
    /* 64 bytes, and 10 more before the first packet went out: no ZLP in between */
    SP_CHECK_INT(sp_usb_cdc_write(&dev, data, 64), 1);
    SP_CHECK_INT(sp_usb_cdc_write(&dev, data, 10), 1);
    SP_CHECK_INT(drain(got, sizeof got, lens, &n_pkts), 74);
    SP_CHECK(n_pkts == 2 && lens[0] == 64 && lens[1] == 10);
    /* exactly 64: one packet then a ZLP */
    SP_CHECK_INT(sp_usb_cdc_write(&dev, data, 64), 1);
    SP_CHECK_INT(drain(got, sizeof got, lens, &n_pkts), 64);
    SP_CHECK(n_pkts == 2 && lens[0] == 64 && lens[1] == 0);
    SP_CHECK_INT(dev.diag.tx_zlps, 2);
    SP_CHECK_INT(hw.double_queue, 0);
}

SP_TEST(test_closed_port_drops_and_counts)
{
    uint8_t data[300], got[512];
    int lens[16], n_pkts;
    memset(data, 0xAA, sizeof data);
    SP_CHECK_INT(enumerate(), 0);
    /* configured, DTR low: dropped, nothing queued on the endpoint */
    SP_CHECK_INT(sp_usb_cdc_write(&dev, data, 40), 0);
    SP_CHECK_INT(dev.diag.tx_dropped_closed, 1);
    SP_CHECK_INT(hw.pending[1], 0);
    SP_CHECK_INT(ctrl_write(0x21, 0x22, 0x0001, 0, NULL, 0), 0);
    SP_CHECK_INT(sp_usb_cdc_write(&dev, data, 300), 1);
    /* DTR falls with 300 - 64 bytes still in the ring: they are flushed, not held */
    SP_CHECK_INT(ctrl_write(0x21, 0x22, 0x0000, 0, NULL, 0), 0);
    SP_CHECK_INT(dev.diag.tx_flushed_bytes, 236);
    SP_CHECK_INT(drain(got, sizeof got, lens, &n_pkts), 64); /* only the packet in the core */
    SP_CHECK_INT(sp_usb_cdc_write(&dev, data, 10), 0);
    SP_CHECK_INT(dev.diag.tx_dropped_closed, 2);
    /* reopened: new frames flow, the old ones do not come back */
    SP_CHECK_INT(ctrl_write(0x21, 0x22, 0x0001, 0, NULL, 0), 0);
    SP_CHECK_INT(sp_usb_cdc_write(&dev, data, 10), 1);
    SP_CHECK_INT(drain(got, sizeof got, lens, &n_pkts), 10);
    /* a full ring refuses the whole frame (never a partial one) */
    while (sp_usb_cdc_write(&dev, data, 300)) {
    }
    SP_CHECK_INT(dev.diag.tx_dropped_full, 1);
    SP_CHECK_INT(dev.tx_head - dev.tx_tail, 236 + 12 * 300); /* 64 went to the core */
}

/* ---- bulk OUT: host commands into the board decoder -------------------------------------- */

SP_TEST(test_commands_from_the_host_reach_the_parser)
{
    static uint8_t wire[SP_BOARD_MAX_WIRE_FRAME * 2], got[SP_BOARD_MAX_WIRE_FRAME * 2];
    static sp_board_msg_t m, out;
    static sp_board_decoder_t dec;
    size_t n, n2, off, used, k, taken = 0;
    int frames = 0, arms;
    SP_CHECK_INT(open_port(), 0);
    memset(&m, 0, sizeof m);
    m.type = SP_BOARD_MSG_HELLO;
    m.u.hello.protocol_major = 1;
    m.u.hello.protocol_minor = 1;
    SP_CHECK_INT(sp_board_encode(&m, 3, wire, sizeof wire, &n), SP_OK);
    m.type = SP_BOARD_MSG_SET_YAW;
    m.u.set_yaw.yaw_raw = -15707963;
    SP_CHECK_INT(sp_board_encode(&m, 4, wire + n, sizeof wire - n, &n2), SP_OK);
    n += n2;
    /* the host sends in packets of 5 bytes, the device arms the endpoint again each time */
    arms = hw.out_arms;
    for (off = 0; off < n; off += k) {
        k = n - off < 5 ? n - off : 5;
        sp_usb_on_out(&dev, 1, wire + off, k);
    }
    SP_CHECK(hw.out_arms > arms);
    taken = sp_usb_cdc_read(&dev, got, sizeof got);
    SP_CHECK_INT(taken, n);
    SP_CHECK_BYTES(got, wire, n);
    sp_board_decoder_init(&dec);
    for (off = 0; off < taken; off += used)
        if (sp_board_decoder_feed(&dec, got + off, taken - off, &used, &out)) {
            frames++;
            if (frames == 2) SP_CHECK_INT(out.u.set_yaw.yaw_raw, -15707963);
        }
    SP_CHECK_INT(frames, 2);
}

SP_TEST(test_out_flow_control_loses_nothing)
{
    uint8_t pkt[64], got[SP_USB_RX_RING + 64];
    size_t i, total = 0, n;
    int sent = 0, arms;
    SP_CHECK_INT(open_port(), 0);
    /* the host sends full packets while the device arms the endpoint; the parser reads none */
    for (;;) {
        arms = hw.out_arms;
        for (i = 0; i < 64; i++) pkt[i] = (uint8_t)(sent * 64 + (int)i);
        sp_usb_on_out(&dev, 1, pkt, 64);
        sent++;
        if (hw.out_arms == arms) break; /* the device stopped arming: the host sees NAKs */
    }
    SP_CHECK_INT(sent, SP_USB_RX_RING / 64);
    SP_CHECK_INT(dev.diag.rx_overflow_bytes, 0);
    arms = hw.out_arms;
    n = sp_usb_cdc_read(&dev, got, 100);
    SP_CHECK_INT(n, 100);
    SP_CHECK_INT(hw.out_arms, arms + 1); /* room again: armed from the main loop */
    total = n + sp_usb_cdc_read(&dev, got + n, sizeof got - n);
    SP_CHECK_INT(total, (size_t)sent * 64);
    for (i = 0; i < total; i++) SP_CHECK_INT(got[i], (uint8_t)i);
}

SP_TEST_MAIN("test_usb_cdc", SP_CASE(test_descriptors_byte_exact),
             SP_CASE(test_config_descriptor_parses_consistently),
             SP_CASE(test_enumeration_as_a_host_does_it), SP_CASE(test_line_coding_and_dtr),
             SP_CASE(test_bad_requests_stall_and_recover),
             SP_CASE(test_board_stream_split_and_reassembled),
             SP_CASE(test_zlp_when_a_transfer_ends_on_a_packet_boundary),
             SP_CASE(test_closed_port_drops_and_counts),
             SP_CASE(test_commands_from_the_host_reach_the_parser),
             SP_CASE(test_out_flow_control_loses_nothing))
