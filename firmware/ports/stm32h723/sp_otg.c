/* sp_otg.c - STM32H723 OTG_HS (full speed, internal PHY) register layer for sp_usb_cdc, from
 * RM0468 (see sp_otg.h). Register access goes through SP_OTG_RD / SP_OTG_WR so that the host
 * tests can run this file against a register model (firmware/tests/test_otg_regs.c). */
#include "sp_otg.h"

#include <stddef.h>

#ifndef SP_OTG_RD
#define SP_OTG_BASE 0x40040000u /* USB1_OTG_HS_PERIPH_BASE, stm32h723xx.h */
#define SP_OTG_RD(off) (*(volatile uint32_t *)(uintptr_t)(SP_OTG_BASE + (off)))
#define SP_OTG_WR(off, v) (*(volatile uint32_t *)(uintptr_t)(SP_OTG_BASE + (off)) = (uint32_t)(v))
#endif

#define RD(off) SP_OTG_RD(off)
#define WR(off, v) SP_OTG_WR(off, v)
#define SETBITS(off, m) WR(off, RD(off) | (m))

#define GINT_RXFLVL (1u << 4)
#define GINT_USBSUSP (1u << 11)
#define GINT_USBRST (1u << 12)
#define GINT_ENUMDNE (1u << 13)
#define GINT_IEPINT (1u << 18)
#define GINT_OEPINT (1u << 19)
#define GRST_CSRST (1u << 0)
#define GRST_RXFFLSH (1u << 4)
#define GRST_TXFFLSH (1u << 5)
#define GRST_AHBIDL (1u << 31)
#define PKTSTS_OUT_DATA 2u  /* OUT data packet received */
#define PKTSTS_SETUP_DATA 6u /* SETUP data packet received */
#define DOEPINT_XFRC (1u << 0)
#define DOEPINT_STUP (1u << 3)
#define DIEPINT_XFRC (1u << 0)

/* ---- the HAL functions (ctx = sp_otg_t) -------------------------------------------------- */

/* RM0468 "IN data transfers": program the transfer size (one packet of n bytes, PKTCNT 1),
 * enable the endpoint (EPENA, CNAK), then push ceil(n / 4) words into its TX FIFO, little
 * endian, the last word padded. A zero-length packet: PKTCNT 1, XFRSIZ 0, no FIFO write. */
static void hal_ep_in(void *ctx, uint8_t ep, const uint8_t *data, size_t n)
{
    size_t i, k;
    (void)ctx;
    WR(OTG_DIEPTSIZ(ep), OTG_TSIZ_PKTCNT(1) | (uint32_t)n);
    WR(OTG_DIEPCTL(ep), RD(OTG_DIEPCTL(ep)) | OTG_EPCTL_EPENA | OTG_EPCTL_CNAK);
    for (i = 0; i < n; i += 4) {
        uint32_t w = 0;
        for (k = 0; k < 4 && i + k < n; k++) w |= (uint32_t)data[i + k] << (8 * k);
        WR(OTG_FIFO(ep), w);
    }
}

static void ep0_out_arm(void)
{
    WR(OTG_DOEPTSIZ(0), OTG_TSIZ_STUPCNT(3) | OTG_TSIZ_PKTCNT(1) | SP_USB_EP0_SIZE);
    SETBITS(OTG_DOEPCTL(0), OTG_EPCTL_EPENA | OTG_EPCTL_CNAK);
}

static void hal_ep_out_arm(void *ctx, uint8_t ep)
{
    (void)ctx;
    WR(OTG_DOEPTSIZ(ep), OTG_TSIZ_PKTCNT(1) | SP_USB_BULK_SIZE);
    SETBITS(OTG_DOEPCTL(ep), OTG_EPCTL_EPENA | OTG_EPCTL_CNAK);
}

/* both directions; the core clears STALL on EP0 itself when the next SETUP arrives */
static void hal_ep0_stall(void *ctx)
{
    (void)ctx;
    SETBITS(OTG_DIEPCTL(0), OTG_EPCTL_STALL);
    SETBITS(OTG_DOEPCTL(0), OTG_EPCTL_STALL);
}

static void flush_tx(uint32_t fifo);

/* halting an IN endpoint also drops the packet it holds (EPDIS if enabled, FIFO flushed);
 * clearing a halt resets the data toggle to DATA0 (USB 2.0 9.4.5: SD0PID) */
static void hal_ep_halt(void *ctx, uint8_t ep_addr, int halt)
{
    uint8_t ep = ep_addr & 0x7Fu;
    uint32_t reg = (ep_addr & 0x80u) ? OTG_DIEPCTL(ep) : OTG_DOEPCTL(ep), v;
    (void)ctx;
    if (halt) {
        v = RD(reg) | OTG_EPCTL_STALL | OTG_EPCTL_SNAK;
        if ((ep_addr & 0x80u) && (v & OTG_EPCTL_EPENA)) v |= OTG_EPCTL_EPDIS;
        WR(reg, v);
        if (ep_addr & 0x80u) flush_tx(ep);
    } else {
        WR(reg, (RD(reg) & ~OTG_EPCTL_STALL) | OTG_EPCTL_SD0PID);
    }
}

/* DAD is written when SET_ADDRESS arrives: the core still answers the status stage on
 * address 0 (RM0468 device programming model, "Set address") */
static void hal_set_address(void *ctx, uint8_t address)
{
    (void)ctx;
    WR(OTG_DCFG, (RD(OTG_DCFG) & ~(0x7Fu << 4)) | ((uint32_t)(address & 0x7Fu) << 4));
}

static void flush_tx(uint32_t fifo) /* fifo 0x10: all */
{
    WR(OTG_GRSTCTL, GRST_TXFFLSH | (fifo << 6));
    while (RD(OTG_GRSTCTL) & GRST_TXFFLSH) {
    }
}

/* RM0468 "Endpoint activation": USBAEP, type, max packet, TX FIFO number, DATA0 */
static void hal_configure(void *ctx, int on)
{
    (void)ctx;
    if (on) {
        WR(OTG_DIEPCTL(1), OTG_EPCTL_USBAEP | OTG_EPCTL_EPTYP_BULK | OTG_EPCTL_TXFNUM(1) |
                               OTG_EPCTL_SD0PID | SP_USB_BULK_SIZE);
        WR(OTG_DIEPCTL(2), OTG_EPCTL_USBAEP | OTG_EPCTL_EPTYP_INTR | OTG_EPCTL_TXFNUM(2) |
                               OTG_EPCTL_SD0PID | SP_USB_NOTIFY_SIZE);
        WR(OTG_DOEPCTL(1), OTG_EPCTL_USBAEP | OTG_EPCTL_EPTYP_BULK | OTG_EPCTL_SD0PID |
                               OTG_EPCTL_SNAK | SP_USB_BULK_SIZE);
        SETBITS(OTG_DAINTMSK, (1u << 1) | (1u << 2) | (1u << 17));
    } else {
        /* deactivate: NAK everything, drop what is in the TX FIFOs (simplified: the EPDIS
         * handshake of RM0468 "Endpoint deactivation" is not waited for) */
        WR(OTG_DIEPCTL(1), OTG_EPCTL_SNAK);
        WR(OTG_DIEPCTL(2), OTG_EPCTL_SNAK);
        WR(OTG_DOEPCTL(1), OTG_EPCTL_SNAK);
        WR(OTG_DAINTMSK, RD(OTG_DAINTMSK) & ~((1u << 1) | (1u << 2) | (1u << 17)));
        flush_tx(1);
        flush_tx(2);
    }
}

sp_usb_hal_t sp_otg_hal(sp_otg_t *otg)
{
    sp_usb_hal_t h;
    h.ep_in = hal_ep_in;
    h.ep_out_arm = hal_ep_out_arm;
    h.ep0_stall = hal_ep0_stall;
    h.ep_halt = hal_ep_halt;
    h.set_address = hal_set_address;
    h.configure = hal_configure;
    h.ctx = otg;
    return h;
}

/* ---- initialisation (RM0468 "Core initialization", "Device initialization") ------------- */
void sp_otg_init(sp_otg_t *otg, sp_usb_cdc_t *dev, void (*delay_ms)(uint32_t ms))
{
    otg->dev = dev;
    otg->irqs = otg->resets = otg->rx_packets = 0;
    WR(OTG_GAHBCFG, RD(OTG_GAHBCFG) & ~1u);             /* global interrupt off */
    WR(OTG_GUSBCFG, RD(OTG_GUSBCFG) | (1u << 6));        /* PHYSEL: full-speed transceiver */
    while (!(RD(OTG_GRSTCTL) & GRST_AHBIDL)) {
    }
    WR(OTG_GRSTCTL, GRST_CSRST);                         /* core soft reset */
    while (RD(OTG_GRSTCTL) & GRST_CSRST) {
    }
    WR(OTG_GCCFG, 1u << 16);                             /* PWRDWN: transceiver on, VBDEN 0 */
    SETBITS(OTG_GOTGCTL, (1u << 6) | (1u << 7));         /* no VBUS pin: B-session valid forced */
    /* force device mode; TRDT 6 (turnaround for full speed, AHB >= 32 MHz, RM0468 TRDT table) */
    WR(OTG_GUSBCFG, (RD(OTG_GUSBCFG) & ~((1u << 29) | (1u << 30) | (0xFu << 10))) | (1u << 30) |
                        (6u << 10));
    delay_ms(25);
    WR(OTG_PCGCCTL, 0u);                                 /* PHY clock not gated */
    WR(OTG_DCFG, (RD(OTG_DCFG) & ~3u) | 3u);             /* DSPD: full speed, internal PHY */
    SETBITS(OTG_DCTL, 1u << 1);                          /* SDIS: stay off the bus for now */
    WR(OTG_GRXFSIZ, OTG_RX_FIFO_WORDS);
    WR(OTG_DIEPTXF0, (OTG_TX0_FIFO_WORDS << 16) | OTG_RX_FIFO_WORDS);
    WR(OTG_DIEPTXF(1), (OTG_TX1_FIFO_WORDS << 16) | (OTG_RX_FIFO_WORDS + OTG_TX0_FIFO_WORDS));
    WR(OTG_DIEPTXF(2), (OTG_TX2_FIFO_WORDS << 16) |
                           (OTG_RX_FIFO_WORDS + OTG_TX0_FIFO_WORDS + OTG_TX1_FIFO_WORDS));
    flush_tx(0x10u);
    WR(OTG_GRSTCTL, GRST_RXFFLSH);
    while (RD(OTG_GRSTCTL) & GRST_RXFFLSH) {
    }
    WR(OTG_DIEPMSK, 0u);
    WR(OTG_DOEPMSK, 0u);
    WR(OTG_DAINTMSK, 0u);
    WR(OTG_GINTSTS, 0xFFFFFFFFu);                        /* rc_w1: clear all */
    WR(OTG_GINTMSK, GINT_RXFLVL | GINT_USBSUSP | GINT_USBRST | GINT_ENUMDNE | GINT_IEPINT |
                        GINT_OEPINT);
    SETBITS(OTG_GAHBCFG, 1u);                            /* global interrupt on */
    WR(OTG_DCTL, RD(OTG_DCTL) & ~(1u << 1));             /* connect: DP pull-up on */
}

/* ---- interrupt ------------------------------------------------------------------------- */

/* RM0468 "Initialization on USB reset" */
static void on_usb_reset(sp_otg_t *otg)
{
    unsigned ep;
    otg->resets++;
    for (ep = 0; ep < 3; ep++) SETBITS(OTG_DOEPCTL(ep), OTG_EPCTL_SNAK);
    WR(OTG_DAINTMSK, 1u | (1u << 16));                   /* IEP0, OEP0 */
    WR(OTG_DOEPMSK, DOEPINT_XFRC | DOEPINT_STUP);
    WR(OTG_DIEPMSK, DIEPINT_XFRC);
    WR(OTG_DCFG, RD(OTG_DCFG) & ~(0x7Fu << 4));          /* address 0 */
    flush_tx(0x10u);
    ep0_out_arm();
    sp_usb_on_bus_reset(otg->dev);
}

/* RM0468 "Initialization on enumeration completion": EP0 max packet 64 (MPSIZ 00), CGINAK */
static void on_enum_done(void)
{
    WR(OTG_DIEPCTL(0), RD(OTG_DIEPCTL(0)) & ~3u);
    SETBITS(OTG_DCTL, 1u << 8);
}

static void read_fifo(uint8_t *dst, size_t n)
{
    size_t i, k;
    for (i = 0; i < n; i += 4) {
        uint32_t w = RD(OTG_FIFO(0));
        for (k = 0; k < 4 && i + k < n; k++) dst[i + k] = (uint8_t)(w >> (8 * k));
    }
}

/* RM0468 "Packet read from the RxFIFO": pop the status, then BCNT bytes of data */
static void on_rx_level(sp_otg_t *otg)
{
    uint32_t st = RD(OTG_GRXSTSP);
    uint8_t ep = (uint8_t)(st & 0xFu);
    size_t bcnt = (st >> 4) & 0x7FFu;
    uint32_t pktsts = (st >> 17) & 0xFu;
    uint8_t skip[4];
    otg->rx_packets++;
    if (pktsts == PKTSTS_SETUP_DATA && bcnt == 8u) {
        read_fifo(otg->setup, 8); /* delivered on the STUP interrupt (setup stage done) */
    } else if (pktsts == PKTSTS_OUT_DATA && bcnt <= sizeof otg->out_buf) {
        read_fifo(otg->out_buf, bcnt);
        sp_usb_on_out(otg->dev, ep, otg->out_buf, bcnt);
    } else {
        for (; bcnt > 0; bcnt -= bcnt < 4 ? bcnt : 4) read_fifo(skip, bcnt < 4 ? bcnt : 4);
    }
}

void sp_otg_irq(sp_otg_t *otg)
{
    uint32_t st = RD(OTG_GINTSTS) & RD(OTG_GINTMSK), daint, v;
    unsigned ep;
    otg->irqs++;
    if (st & GINT_USBRST) {
        WR(OTG_GINTSTS, GINT_USBRST);
        on_usb_reset(otg);
    }
    if (st & GINT_ENUMDNE) {
        WR(OTG_GINTSTS, GINT_ENUMDNE);
        on_enum_done();
    }
    if (st & GINT_USBSUSP) WR(OTG_GINTSTS, GINT_USBSUSP);
    while (RD(OTG_GINTSTS) & GINT_RXFLVL) on_rx_level(otg); /* not clearable: drain */
    daint = RD(OTG_DAINT) & RD(OTG_DAINTMSK);
    if (st & GINT_OEPINT) {
        for (ep = 0; ep < 2; ep++) {
            if (!(daint & (1u << (16 + ep)))) continue;
            v = RD(OTG_DOEPINT(ep));
            WR(OTG_DOEPINT(ep), v); /* rc_w1 */
            if (ep == 0 && (v & DOEPINT_STUP)) {
                sp_usb_on_setup(otg->dev, otg->setup);
                ep0_out_arm();
            } else if (ep == 0 && (v & DOEPINT_XFRC)) {
                ep0_out_arm(); /* ready for the next data / status packet */
            }
        }
    }
    if (st & GINT_IEPINT) {
        for (ep = 0; ep < 3; ep++) {
            if (!(daint & (1u << ep))) continue;
            v = RD(OTG_DIEPINT(ep));
            WR(OTG_DIEPINT(ep), v);
            if (v & DIEPINT_XFRC) sp_usb_on_in_complete(otg->dev, (uint8_t)ep);
        }
    }
}
