/* sp_otg.h - the thin register layer under drivers/sp_usb_cdc for the STM32H723's USB OTG_HS
 * core in device mode at full speed with its internal full-speed PHY (PA11 DM / PA12 DP).
 * Written from ST RM0468 Rev 3, chapter "USB on-the-go high-speed (OTG_HS)": the core
 * initialisation, device initialisation, "Initialization on USB reset", "Initialization on
 * enumeration completion", FIFO RAM allocation and the OTG_* register descriptions (offsets and
 * bit positions below); bit names as in ST's CMSIS device header stm32h723xx.h.
 * Everything here runs in the OTG_HS interrupt except sp_otg_init().
 * NOT RUN ON HARDWARE: see docs/firmware.md. */
#ifndef SP_OTG_H
#define SP_OTG_H

#include <stdint.h>

#include "sp_usb_cdc.h"

/* register offsets from the OTG_HS base 0x40040000 (RM0468 OTG_HS register map) */
#define OTG_GOTGCTL 0x000u   /* BVALOEN 6, BVALOVAL 7 */
#define OTG_GAHBCFG 0x008u   /* GINTMSK 0 (global interrupt enable) */
#define OTG_GUSBCFG 0x00Cu   /* PHYSEL 6, TRDT [13:10], FHMOD 29, FDMOD 30 */
#define OTG_GRSTCTL 0x010u   /* CSRST 0, RXFFLSH 4, TXFFLSH 5, TXFNUM [10:6], AHBIDL 31 */
#define OTG_GINTSTS 0x014u   /* RXFLVL 4, USBSUSP 11, USBRST 12, ENUMDNE 13, IEPINT 18, OEPINT 19 */
#define OTG_GINTMSK 0x018u
#define OTG_GRXSTSP 0x020u   /* EPNUM [3:0], BCNT [14:4], DPID [16:15], PKTSTS [20:17] */
#define OTG_GRXFSIZ 0x024u   /* RXFD [15:0], words */
#define OTG_DIEPTXF0 0x028u  /* TX0FSA [15:0], TX0FD [31:16], words */
#define OTG_GCCFG 0x038u     /* PWRDWN 16, VBDEN 21 */
#define OTG_DIEPTXF(n) (0x104u + 4u * ((n) - 1u)) /* INEPTXSA [15:0], INEPTXFD [31:16] */
#define OTG_DCFG 0x800u      /* DSPD [1:0] (3: full speed, internal PHY), DAD [10:4] */
#define OTG_DCTL 0x804u      /* SDIS 1, CGINAK 8 */
#define OTG_DIEPMSK 0x810u   /* XFRCM 0 */
#define OTG_DOEPMSK 0x814u   /* XFRCM 0, STUPM 3 */
#define OTG_DAINT 0x818u     /* IEPINT [15:0], OEPINT [31:16] */
#define OTG_DAINTMSK 0x81Cu
#define OTG_DIEPCTL(n) (0x900u + 0x20u * (n))
#define OTG_DIEPINT(n) (0x908u + 0x20u * (n)) /* XFRC 0 */
#define OTG_DIEPTSIZ(n) (0x910u + 0x20u * (n)) /* XFRSIZ [18:0] (EP0 [6:0]), PKTCNT [28:19] */
#define OTG_DOEPCTL(n) (0xB00u + 0x20u * (n))
#define OTG_DOEPINT(n) (0xB08u + 0x20u * (n)) /* XFRC 0, STUP 3 */
#define OTG_DOEPTSIZ(n) (0xB10u + 0x20u * (n)) /* XFRSIZ, PKTCNT [28:19], STUPCNT [30:29] */
#define OTG_PCGCCTL 0xE00u
#define OTG_FIFO(n) (0x1000u + 0x1000u * (n)) /* push (IN ep n) / pop (RX FIFO, n = 0) */

/* DIEPCTLx / DOEPCTLx bits */
#define OTG_EPCTL_USBAEP (1u << 15)
#define OTG_EPCTL_EPTYP_BULK (2u << 18)
#define OTG_EPCTL_EPTYP_INTR (3u << 18)
#define OTG_EPCTL_STALL (1u << 21)
#define OTG_EPCTL_TXFNUM(n) ((uint32_t)(n) << 22)
#define OTG_EPCTL_CNAK (1u << 26)
#define OTG_EPCTL_SNAK (1u << 27)
#define OTG_EPCTL_SD0PID (1u << 28)
#define OTG_EPCTL_EPDIS (1u << 30)
#define OTG_EPCTL_EPENA (1u << 31)
#define OTG_TSIZ_PKTCNT(n) ((uint32_t)(n) << 19)
#define OTG_TSIZ_STUPCNT(n) ((uint32_t)(n) << 29)

/* FIFO RAM (RM0468: 4 Kbytes = 1024 words on OTG_HS), in words. Receive FIFO from RM0468's
 * rule (5 x control endpoints + 8) + (largest packet / 4 + 1) + 2 x OUT endpoints + 1 = 35
 * words at least; 128 leaves room for back-to-back packets. Each TX FIFO holds a whole max
 * packet, so a packet is written in one go when its endpoint is enabled. */
#define OTG_RX_FIFO_WORDS 128u
#define OTG_TX0_FIFO_WORDS 32u   /* EP0: 64 bytes + room */
#define OTG_TX1_FIFO_WORDS 128u  /* bulk IN: 512 bytes */
#define OTG_TX2_FIFO_WORDS 16u   /* interrupt IN: 16 bytes */
#define OTG_FIFO_RAM_WORDS 1024u

typedef struct {
    sp_usb_cdc_t *dev;           /* where events go */
    uint8_t setup[8];            /* the last SETUP packet popped from the RX FIFO */
    uint8_t out_buf[64];
    uint32_t irqs, resets, rx_packets;
} sp_otg_t;

/* The HAL table for sp_usb_cdc_init() (ctx = otg). */
sp_usb_hal_t sp_otg_hal(sp_otg_t *otg);
/* Core soft reset, device mode at full speed on the internal PHY, FIFOs, interrupts, connect
 * (pull-up on). The USB clock (48 MHz) and the PA11/PA12 pins must be set up before. delay_ms
 * waits at least that long (RM0468: 25 ms after forcing device mode). */
void sp_otg_init(sp_otg_t *otg, sp_usb_cdc_t *dev, void (*delay_ms)(uint32_t ms));
/* The OTG_HS interrupt: bus reset, enumeration done, RX FIFO, IN/OUT endpoint events. */
void sp_otg_irq(sp_otg_t *otg);

#endif /* SP_OTG_H */
