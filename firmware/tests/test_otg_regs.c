/* test_otg_regs.c - ports/stm32h723/sp_otg.c against a register model of the OTG_HS core: the
 * exact register writes of the core/device initialisation, endpoint activation and an IN
 * transfer (transfer size, then EPENA | CNAK, then the TX FIFO words), and a SETUP travelling
 * from the RX FIFO through the interrupt into sp_usb_cdc and back out as FIFO writes.
 * Expected values are written out from the RM0468 bit positions (OTG_DIEPCTLx: MPSIZ [10:0],
 * USBAEP 15, EPTYP [19:18], STALL 21, TXFNUM [25:22], CNAK 26, SNAK 27, SD0PID 28, EPENA 31;
 * OTG_DIEPTSIZx: XFRSIZ [18:0], PKTCNT [28:19]; OTG_DOEPTSIZ0 STUPCNT [30:29]; DFIFO of
 * endpoint n at 0x1000 + n * 0x1000), not from the macros of sp_otg.h. */
#include <stdint.h>
#include <string.h>

#include "sp_test.h"
#include "sp_usb_cdc.h"

/* ---- the register model ---------------------------------------------------------------- */
typedef struct {
    uint32_t off, val;
} wr_t;

static uint32_t regs[0x1000 / 4]; /* 0x000 ... 0xFFF */
static wr_t wlog[512];
static int n_wlog;
static uint32_t rxsts[8], rxwords[32];
static int n_rxsts, i_rxsts, n_rxwords, i_rxwords;
static uint32_t delay_total_ms;
static int delay_at; /* index in wlog when delay_ms ran */

static int is_w1c(uint32_t off)
{
    return off == 0x014u || (off >= 0x900u && off < 0xC00u && (off & 0x1Fu) == 0x08u);
}

static void model_wr(uint32_t off, uint32_t v)
{
    if (n_wlog < (int)(sizeof wlog / sizeof wlog[0])) {
        wlog[n_wlog].off = off;
        wlog[n_wlog].val = v;
        n_wlog++;
    }
    if (off >= 0x1000u) return; /* FIFO push: only logged */
    if (off == 0x010u)
        regs[off / 4] = v & ~0x31u; /* CSRST, RXFFLSH, TXFFLSH clear themselves at once */
    else if (is_w1c(off))
        regs[off / 4] &= ~v;
    else
        regs[off / 4] = v;
}

static uint32_t model_rd(uint32_t off)
{
    if (off == 0x010u) return regs[off / 4] | (1u << 31); /* AHBIDL */
    if (off == 0x014u) return regs[off / 4] | (i_rxsts < n_rxsts ? 1u << 4 : 0u); /* RXFLVL */
    if (off == 0x020u) return i_rxsts < n_rxsts ? rxsts[i_rxsts++] : 0u;           /* GRXSTSP */
    if (off == 0x1000u) return i_rxwords < n_rxwords ? rxwords[i_rxwords++] : 0u;   /* RX FIFO */
    return off < 0x1000u ? regs[off / 4] : 0u;
}

#define SP_OTG_RD(off) model_rd(off)
#define SP_OTG_WR(off, v) model_wr((off), (uint32_t)(v))
#include "../ports/stm32h723/sp_otg.c"

static sp_otg_t otg;
static sp_usb_cdc_t dev;
static sp_usb_hal_t hal;

static void delay_stub(uint32_t ms)
{
    delay_total_ms += ms;
    delay_at = n_wlog;
}

static void model_reset(void)
{
    memset(regs, 0, sizeof regs);
    n_wlog = n_rxsts = i_rxsts = n_rxwords = i_rxwords = 0;
    delay_total_ms = 0;
    delay_at = -1;
}

static void boot(void)
{
    model_reset();
    hal = sp_otg_hal(&otg);
    sp_usb_cdc_init(&dev, &hal, NULL);
    sp_otg_init(&otg, &dev, delay_stub);
}

static uint32_t reg(uint32_t off) { return regs[off / 4]; }

/* index of the last write to off in the log, -1 if none */
static int last_write(uint32_t off)
{
    int i;
    for (i = n_wlog - 1; i >= 0; i--)
        if (wlog[i].off == off) return i;
    return -1;
}

SP_TEST(test_init_sequence)
{
    int i, fdmod_at = -1, gint_at, connect_at;
    boot();
    /* GUSBCFG: FDMOD (30) set, FHMOD (29) clear, PHYSEL (6), TRDT [13:10] = 6 */
    SP_CHECK(reg(0x00C) & (1u << 30));
    SP_CHECK(!(reg(0x00C) & (1u << 29)));
    SP_CHECK(reg(0x00C) & (1u << 6));
    SP_CHECK_INT((reg(0x00C) >> 10) & 0xFu, 6);
    for (i = 0; i < n_wlog; i++)
        if (wlog[i].off == 0x00C && (wlog[i].val & (1u << 30)) && fdmod_at < 0) fdmod_at = i;
    SP_CHECK(fdmod_at >= 0 && delay_at > fdmod_at); /* the 25 ms wait comes after forcing the mode */
    SP_CHECK(delay_total_ms >= 25u);
    /* a core soft reset (GRSTCTL CSRST) before forcing the mode */
    for (i = 0; i < fdmod_at; i++)
        if (wlog[i].off == 0x010 && (wlog[i].val & 1u)) break;
    SP_CHECK(i < fdmod_at);
    SP_CHECK_INT(reg(0x038), 1u << 16);               /* GCCFG: PWRDWN, no VBDEN */
    SP_CHECK_INT(reg(0x000) & 0xC0u, 0xC0u);          /* GOTGCTL BVALOEN | BVALOVAL */
    SP_CHECK_INT(reg(0x800) & 3u, 3u);                /* DCFG DSPD: FS, internal PHY */
    /* FIFO RAM: RX 128 words at 0, TX0 32 at 128, TX1 128 at 160, TX2 16 at 288 */
    SP_CHECK_INT(reg(0x024), 128u);
    SP_CHECK_INT(reg(0x028), (32u << 16) | 128u);
    SP_CHECK_INT(reg(0x104), (128u << 16) | 160u);
    SP_CHECK_INT(reg(0x108), (16u << 16) | 288u);
    SP_CHECK(288u + 16u <= 1024u);                  /* 4 Kbytes of FIFO RAM */
    SP_CHECK(32u * 4u >= 64u && 128u * 4u >= 64u && 16u * 4u >= SP_USB_NOTIFY_SIZE);
    /* interrupts: RXFLVL 4, USBSUSP 11, USBRST 12, ENUMDNE 13, IEPINT 18, OEPINT 19; global on */
    SP_CHECK_INT(reg(0x018), (1u << 4) | (1u << 11) | (1u << 12) | (1u << 13) | (1u << 18) | (1u << 19));
    SP_CHECK(reg(0x008) & 1u);
    /* DCTL SDIS cleared last: the pull-up goes on only when everything else is set */
    gint_at = last_write(0x008);
    connect_at = last_write(0x804);
    SP_CHECK(!(reg(0x804) & 2u));
    SP_CHECK(connect_at == n_wlog - 1 && connect_at > gint_at);
}

SP_TEST(test_in_transfer_register_writes)
{
    static const uint8_t data[10] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10};
    uint32_t ctl0;
    int base;
    boot();
    hal.configure(hal.ctx, 1);
    ctl0 = reg(0x920);
    SP_CHECK(!(ctl0 & (1u << 31)));
    base = n_wlog;
    hal.ep_in(hal.ctx, 1, data, sizeof data);
    SP_CHECK_INT(n_wlog - base, 2 + 3);
    /* 1. DIEPTSIZ1 (0x930): PKTCNT 1, XFRSIZ 10 */
    SP_CHECK_INT(wlog[base].off, 0x930);
    SP_CHECK_INT(wlog[base].val, (1u << 19) | 10u);
    /* 2. DIEPCTL1 (0x920): EPENA 31 and CNAK 26 added, the rest kept */
    SP_CHECK_INT(wlog[base + 1].off, 0x920);
    SP_CHECK_INT(wlog[base + 1].val, ctl0 | 0x80000000u | 0x04000000u);
    /* 3. three words into endpoint 1's FIFO at 0x2000, little endian, the last one padded */
    SP_CHECK(wlog[base + 2].off == 0x2000 && wlog[base + 3].off == 0x2000 && wlog[base + 4].off == 0x2000);
    SP_CHECK_INT(wlog[base + 2].val, 0x04030201u);
    SP_CHECK_INT(wlog[base + 3].val, 0x08070605u);
    SP_CHECK_INT(wlog[base + 4].val, 0x00000A09u);
    /* a zero-length packet: PKTCNT 1, XFRSIZ 0, enabled, nothing pushed */
    base = n_wlog;
    hal.ep_in(hal.ctx, 1, NULL, 0);
    SP_CHECK_INT(n_wlog - base, 2);
    SP_CHECK_INT(wlog[base].val, 1u << 19);
    SP_CHECK(wlog[base + 1].off == 0x920 && (wlog[base + 1].val & 0x84000000u) == 0x84000000u);
    /* endpoint 0, 64 bytes: DIEPTSIZ0 0x910, DIEPCTL0 0x900, 16 words at 0x1000 */
    {
        uint8_t big[64];
        int i;
        for (i = 0; i < 64; i++) big[i] = (uint8_t)i;
        base = n_wlog;
        hal.ep_in(hal.ctx, 0, big, 64);
        SP_CHECK_INT(n_wlog - base, 2 + 16);
        SP_CHECK(wlog[base].off == 0x910 && wlog[base].val == ((1u << 19) | 64u));
        SP_CHECK(wlog[base + 1].off == 0x900 && (wlog[base + 1].val & 0x84000000u) == 0x84000000u);
        for (i = 0; i < 16; i++) SP_CHECK(wlog[base + 2 + i].off == 0x1000);
        SP_CHECK_INT(wlog[base + 2 + 15].val, 0x3F3E3D3Cu);
    }
}

SP_TEST(test_endpoint_activation_stall_address)
{
    boot();
    hal.configure(hal.ctx, 1);
    /* bulk IN 1: SD0PID | TXFNUM 1 | EPTYP 2 | USBAEP | MPSIZ 64 */
    SP_CHECK_INT(reg(0x920), 0x10000000u | (1u << 22) | (2u << 18) | (1u << 15) | 64u);
    /* interrupt IN 2: SD0PID | TXFNUM 2 | EPTYP 3 | USBAEP | MPSIZ 16 */
    SP_CHECK_INT(reg(0x940), 0x10000000u | (2u << 22) | (3u << 18) | (1u << 15) | 16u);
    /* bulk OUT 1: SD0PID | SNAK | EPTYP 2 | USBAEP | MPSIZ 64 */
    SP_CHECK_INT(reg(0xB20), 0x10000000u | (1u << 27) | (2u << 18) | (1u << 15) | 64u);
    SP_CHECK_INT(reg(0x81C) & 0x20006u, 0x20006u); /* DAINTMSK IEP1, IEP2, OEP1 */
    /* arming OUT 1: DOEPTSIZ1 PKTCNT 1 | 64, then EPENA | CNAK */
    hal.ep_out_arm(hal.ctx, 1);
    SP_CHECK_INT(reg(0xB30), (1u << 19) | 64u);
    SP_CHECK_INT(reg(0xB20) & 0x84000000u, 0x84000000u);
    /* halt and its clear on bulk IN: STALL 21; a packet in the core is dropped (EPDIS 30, SNAK
     * 27, then GRSTCTL TXFFLSH 5 with TXFNUM [10:6] = 1); the clear resets the toggle (SD0PID) */
    hal.ep_in(hal.ctx, 1, NULL, 0);
    hal.ep_halt(hal.ctx, 0x81, 1);
    SP_CHECK(reg(0x920) & (1u << 21));
    {
        int ctl = last_write(0x920), rst = last_write(0x010);
        SP_CHECK_INT(wlog[ctl].val & 0x48200000u, 0x48200000u);
        SP_CHECK(rst > ctl && wlog[rst].val == ((1u << 5) | (1u << 6)));
    }
    hal.ep_halt(hal.ctx, 0x81, 0);
    SP_CHECK(!(reg(0x920) & (1u << 21)) && (wlog[n_wlog - 1].val & (1u << 28)));
    /* EP0 protocol stall: both directions */
    hal.ep0_stall(hal.ctx);
    SP_CHECK((reg(0x900) & (1u << 21)) && (reg(0xB00) & (1u << 21)));
    /* SET_ADDRESS 42: DCFG DAD [10:4], DSPD kept */
    hal.set_address(hal.ctx, 42);
    SP_CHECK_INT((reg(0x800) >> 4) & 0x7Fu, 42);
    SP_CHECK_INT(reg(0x800) & 3u, 3u);
}

static void push_setup(const uint8_t s[8])
{
    rxsts[n_rxsts++] = (6u << 17) | (8u << 4) | 0u; /* PKTSTS 6 SETUP data, BCNT 8, EP 0 */
    rxwords[n_rxwords++] = (uint32_t)s[0] | ((uint32_t)s[1] << 8) | ((uint32_t)s[2] << 16) | ((uint32_t)s[3] << 24);
    rxwords[n_rxwords++] = (uint32_t)s[4] | ((uint32_t)s[5] << 8) | ((uint32_t)s[6] << 16) | ((uint32_t)s[7] << 24);
    regs[0x014 / 4] |= 1u << 19;  /* OEPINT */
    regs[0x818 / 4] = 1u << 16;   /* DAINT OEP0 */
    regs[0xB08 / 4] |= 1u << 3;   /* DOEPINT0 STUP */
}

SP_TEST(test_setup_through_the_interrupt)
{
    static const uint8_t get_dev[8] = {0x80, 0x06, 0x00, 0x01, 0x00, 0x00, 0x12, 0x00};
    int base, i, words = 0;
    uint8_t got[20];
    boot();
    /* bus reset */
    regs[0x014 / 4] = 1u << 12;
    sp_otg_irq(&otg);
    SP_CHECK_INT(dev.diag.bus_resets, 1);
    SP_CHECK_INT(reg(0x81C), 0x00010001u);                  /* DAINTMSK IEP0 | OEP0 */
    SP_CHECK_INT(reg(0xB10), (3u << 29) | (1u << 19) | 64u); /* STUPCNT 3, PKTCNT 1, 64 */
    SP_CHECK_INT(reg(0xB00) & 0x84000000u, 0x84000000u);    /* EP0 OUT enabled */
    SP_CHECK_INT((reg(0x800) >> 4) & 0x7Fu, 0);
    /* enumeration done: EP0 MPSIZ 00 (64 bytes), CGINAK */
    regs[0x014 / 4] = 1u << 13;
    sp_otg_irq(&otg);
    SP_CHECK_INT(reg(0x900) & 3u, 0);
    SP_CHECK(reg(0x804) & (1u << 8));
    /* GET_DESCRIPTOR(device): popped from the RX FIFO, delivered on STUP, answered in the FIFO */
    push_setup(get_dev);
    base = n_wlog;
    sp_otg_irq(&otg);
    SP_CHECK_INT(dev.diag.setups, 1);
    SP_CHECK_INT(i_rxwords, 2);
    SP_CHECK_INT(reg(0x910), (1u << 19) | 18u);
    for (i = base; i < n_wlog; i++)
        if (wlog[i].off == 0x1000u) {
            int k;
            for (k = 0; k < 4 && words * 4 + k < 20; k++) got[words * 4 + k] = (uint8_t)(wlog[i].val >> (8 * k));
            words++;
        }
    SP_CHECK_INT(words, 5);
    SP_CHECK_BYTES(got, sp_usb_device_desc, 18);
    SP_CHECK_INT(reg(0xB00) & 0x84000000u, 0x84000000u); /* EP0 OUT re-armed for the status */
    /* IN transfer complete on EP0: the device now waits for the host's status packet */
    regs[0x014 / 4] = 1u << 18;
    regs[0x818 / 4] = 1u << 0;
    regs[0x908 / 4] = 1u << 0;
    sp_otg_irq(&otg);
    SP_CHECK_INT(dev.ctrl, SP_USB_CTRL_STATUS_OUT);
    SP_CHECK_INT(reg(0x908), 0); /* XFRC cleared (rc_w1) */
    /* the host's zero-length status OUT (PKTSTS 2, BCNT 0) ends the transfer */
    rxsts[n_rxsts++] = (2u << 17) | 0u;
    regs[0x014 / 4] = 0;
    sp_otg_irq(&otg);
    SP_CHECK_INT(dev.ctrl, SP_USB_CTRL_IDLE);
}

SP_TEST_MAIN("test_otg_regs", SP_CASE(test_init_sequence), SP_CASE(test_in_transfer_register_writes),
             SP_CASE(test_endpoint_activation_stall_address), SP_CASE(test_setup_through_the_interrupt))
