/* main.c - the Smart Prism board on an STM32H723ZG (NUCLEO-H723ZG pin-out): clock tree to
 * 550 MHz, a 64-bit microsecond timebase, the SCH16T on SPI1, the CS20's RS-232 on USART2 (RX
 * interrupt -> sp_rs232), the board link on USART3 (the ST-LINK virtual COM port) and on the
 * MCU's own USB (OTG_HS, full speed, internal PHY: a CDC-ACM virtual COM port, drivers/sp_usb_cdc
 * over sp_otg.c), and the application loop of firmware/app. Register level, written from ST
 * RM0468 (h723_regs.h, sp_otg.h). NOT RUN ON HARDWARE (docs/firmware.md says what was and was
 * not checked).
 *
 * Pins (NUCLEO-H723ZG, MB1364; from ST UM2407 as quoted in board-support code, unverified):
 *   SPI1  SCK PA5, MISO PA6, MOSI PB5 (AF5), SCH16T CS PD14 (GPIO, active low)
 *   USART2 TX PD5, RX PD6 (AF7): RS-232 via a MAX3232-class level shifter to the CS20
 *   USART3 TX PD8, RX PD9 (AF7): ST-LINK VCP, the board link at 921600 Bd
 *   OTG_HS DM PA11, DP PA12 (AF10, the internal full-speed PHY): USB connector CN13; no VBUS
 *   sensing (PA9 not used: the B-session is forced valid)
 *   LD1 green PB0: heartbeat
 */
#include <stdint.h>
#include <string.h>

#include "h723_regs.h"
#include "sp_app.h"
#include "sp_otg.h"
#include "sp_usb_cdc.h"

#define HSE_HZ 8000000u       /* NUCLEO: 8 MHz from the ST-LINK MCO, HSE bypass */
#define SYSCLK_HZ 550000000u  /* needs the CPUFREQ_BOOST option byte (else 520 MHz max) */
#define PCLK1_HZ 137500000u   /* APB1 = HCLK 275 MHz / 2 */
#define TIM2_CLK_HZ 275000000u /* APB1 timer clock = 2 x PCLK1 (APB prescaler != 1) */
#define SPI123_CLK_HZ 137500000u /* pll1_q_ck (reset default kernel clock of SPI1-3) */
#define RTS_BAUD 115200u
#ifndef LINK_BAUD
#define LINK_BAUD 921600u     /* board link: ~10 kB/s is ~90 % of 115200 Bd; -DLINK_BAUD=... */
#endif
#ifndef LINK_OUTPUTS
#define LINK_OUTPUTS 3u       /* board stream on: 1 the UART, 2 USB-CDC, 3 both (-DLINK_OUTPUTS=...) */
#endif
#define LINK_UART 1u
#define LINK_USB 2u
#if (LINK_OUTPUTS & 3u) == 0u
#error "LINK_OUTPUTS must name the UART (1), USB (2) or both (3)"
#endif
#define LINK_TX_BYTES 8192u   /* power of two */
#define LINK_RX_BYTES 512u

static sp_app_t app;
static sp_usb_cdc_t usb;
static sp_otg_t otg;
static int usb_up;  /* USB-CDC initialised (else its link is off, the UART carries on) */
static volatile uint32_t tim2_high;  /* upper 32 bits of the us counter */
static volatile uint8_t link_tx[LINK_TX_BYTES];
static volatile uint32_t link_tx_head, link_tx_tail;
static volatile uint8_t link_rx[LINK_RX_BYTES];
static volatile uint32_t link_rx_head, link_rx_tail;

static void irq_enable(int irq, uint8_t priority)
{
    *(volatile uint8_t *)(uintptr_t)NVIC_IPR(irq) = (uint8_t)(priority << 4);  /* 4 bits */
    REG32(NVIC_ISER((unsigned)irq / 32u)) = 1u << ((unsigned)irq % 32u);
}

static void irq_off(void) { __asm volatile("cpsid i" ::: "memory"); }
static void irq_on(void) { __asm volatile("cpsie i" ::: "memory"); }

/* ---- clock tree: HSE 8 MHz bypass -> PLL1 (M 4, N 275, P 1, Q 4, R 2) -> 550 MHz ------------ */
static void clock_init(void)
{
    /* supply: LDO (the H723 has no SMPS); written once after reset, then wait ACTVOSRDY */
    REG32(PWR_CR3) = (REG32(PWR_CR3) & ~1u) | 2u;
    while (!(REG32(PWR_CSR1) & (1u << 13))) {
    }
    REG32(PWR_D3CR) &= ~(3u << 14);  /* VOS0 */
    while (!(REG32(PWR_D3CR) & (1u << 13))) {
    }
    /* flash: 3 wait states and WRHIGHFREQ 3 for a 275 MHz AXI clock at VOS0 (RM0468 table
     * "FLASH recommended number of wait states"; check this value before the first flash) */
    REG32(FLASH_ACR) = (REG32(FLASH_ACR) & ~0x3Fu) | 3u | (3u << 4);
    while ((REG32(FLASH_ACR) & 0xFu) != 3u) {
    }
    REG32(RCC_CR) |= RCC_CR_HSEBYP;
    REG32(RCC_CR) |= RCC_CR_HSEON;
    while (!(REG32(RCC_CR) & RCC_CR_HSERDY)) {
    }
    REG32(RCC_PLLCKSELR) = (REG32(RCC_PLLCKSELR) & ~((0x3Fu << 4) | 3u)) | (4u << 4) | 2u;
    /* PLL1: input 2 MHz (RGE 00 = 1-2 MHz), wide VCO, integer N, P/Q/R outputs on */
    REG32(RCC_PLLCFGR) = (REG32(RCC_PLLCFGR) & ~0xFu) | (1u << 16) | (1u << 17) | (1u << 18);
    REG32(RCC_PLL1DIVR) = (275u - 1u) | ((1u - 1u) << 9) | ((4u - 1u) << 16) | ((2u - 1u) << 24);
    REG32(RCC_CR) |= RCC_CR_PLL1ON;
    while (!(REG32(RCC_CR) & RCC_CR_PLL1RDY)) {
    }
    /* CPU /1 (550), AHB /2 (275), APB1..4 /2 (137.5) */
    REG32(RCC_D1CFGR) = (0u << 8) | (4u << 4) | 8u;
    REG32(RCC_D2CFGR) = (4u << 8) | (4u << 4);
    REG32(RCC_D3CFGR) = 4u << 4;
    REG32(RCC_CFGR) = (REG32(RCC_CFGR) & ~7u) | 3u;
    while (((REG32(RCC_CFGR) >> 3) & 7u) != 3u) {
    }
}

/* ---- GPIO ----------------------------------------------------------------------------------- */
static void pin_af(uint32_t port, unsigned pin, unsigned af)
{
    REG32(GPIO_MODER(port)) = (REG32(GPIO_MODER(port)) & ~(3u << (2 * pin))) | (2u << (2 * pin));
    REG32(GPIO_OSPEEDR(port)) |= 2u << (2 * pin);  /* high speed */
    if (pin < 8)
        REG32(GPIO_AFRL(port)) = (REG32(GPIO_AFRL(port)) & ~(0xFu << (4 * pin))) | (af << (4 * pin));
    else
        REG32(GPIO_AFRH(port)) =
            (REG32(GPIO_AFRH(port)) & ~(0xFu << (4 * (pin - 8)))) | (af << (4 * (pin - 8)));
}

static void pin_out(uint32_t port, unsigned pin, int high)
{
    REG32(GPIO_BSRR(port)) = high ? 1u << pin : 1u << (pin + 16);
    REG32(GPIO_MODER(port)) = (REG32(GPIO_MODER(port)) & ~(3u << (2 * pin))) | (1u << (2 * pin));
}

static void gpio_init(void)
{
    REG32(RCC_AHB4ENR) |= (1u << 0) | (1u << 1) | (1u << 3);  /* GPIOA, B, D */
    (void)REG32(RCC_AHB4ENR);
    pin_af(GPIOA_BASE, 5, 5);  /* SPI1 SCK */
    pin_af(GPIOA_BASE, 6, 5);  /* SPI1 MISO */
    pin_af(GPIOB_BASE, 5, 5);  /* SPI1 MOSI */
    pin_out(GPIOD_BASE, 14, 1); /* SCH16T CS idle high */
    pin_af(GPIOD_BASE, 5, 7);  /* USART2 TX */
    pin_af(GPIOD_BASE, 6, 7);  /* USART2 RX */
    pin_af(GPIOD_BASE, 8, 7);  /* USART3 TX */
    pin_af(GPIOD_BASE, 9, 7);  /* USART3 RX */
    pin_out(GPIOB_BASE, 0, 0); /* LD1 */
}

/* ---- us timebase: TIM2 (32 bit) at 1 MHz, extended to 64 bits on overflow ------------------ */
static void timebase_init(void)
{
    REG32(RCC_APB1LENR) |= 1u << 0;
    (void)REG32(RCC_APB1LENR);
    REG32(TIM_PSC(TIM2_BASE)) = TIM2_CLK_HZ / 1000000u - 1u;
    REG32(TIM_ARR(TIM2_BASE)) = 0xFFFFFFFFu;
    REG32(TIM_CR1(TIM2_BASE)) = 1u << 2;  /* URS: only overflow raises UIF */
    REG32(TIM_EGR(TIM2_BASE)) = 1u;       /* load PSC */
    REG32(TIM_SR(TIM2_BASE)) = 0u;
    REG32(TIM_DIER(TIM2_BASE)) = 1u;
    irq_enable(TIM2_IRQn, 1);
    REG32(TIM_CR1(TIM2_BASE)) |= 1u;
}

void TIM2_IRQHandler(void)
{
    if (REG32(TIM_SR(TIM2_BASE)) & 1u) {
        REG32(TIM_SR(TIM2_BASE)) = ~1u;
        tim2_high++;
    }
}

static uint64_t now_us(void *ctx)
{
    uint32_t hi, lo;
    (void)ctx;
    irq_off();
    hi = tim2_high;
    lo = REG32(TIM_CNT(TIM2_BASE));
    if ((REG32(TIM_SR(TIM2_BASE)) & 1u) && lo < 0x80000000u) hi++;  /* overflow not yet served */
    irq_on();
    return ((uint64_t)hi << 32) | lo;
}

/* ---- USART2: RS-232 from the CS20, receive interrupt into sp_rs232 -------------------------- */
static void usart_init(uint32_t base, uint32_t baud, int rx_irq)
{
    REG32(USART_CR1(base)) = 0u;
    REG32(USART_BRR(base)) = (PCLK1_HZ + baud / 2u) / baud;  /* oversampling by 16 */
    REG32(USART_CR3(base)) = 1u;  /* EIE: framing/noise/overrun raise the interrupt too */
    REG32(USART_CR1(base)) = (1u << 3) | (1u << 2) | (rx_irq ? 1u << 5 : 0u);
    REG32(USART_CR1(base)) |= 1u;
}

void USART2_IRQHandler(void)
{
    uint32_t isr = REG32(USART_ISR(USART2_BASE)), flags = 0;
    if (isr & (1u << 3)) flags |= SP_RS232_HW_OVERRUN;
    if (isr & (1u << 1)) flags |= SP_RS232_HW_FRAMING;
    if (isr & (1u << 0)) flags |= SP_RS232_HW_PARITY;
    if (isr & (1u << 2)) flags |= SP_RS232_HW_NOISE;
    REG32(USART_ICR(USART2_BASE)) = 0xFu;
    if (isr & (1u << 5)) {
        uint8_t byte = (uint8_t)REG32(USART_RDR(USART2_BASE));
        sp_rs232_isr_byte(&app.rs232, byte, flags, now_us(0));
    }
}

/* ---- USART3: the board link (TX ring + TXE interrupt, RX ring for host commands) ------------ */
void USART3_IRQHandler(void)
{
    uint32_t isr = REG32(USART_ISR(USART3_BASE));
    REG32(USART_ICR(USART3_BASE)) = 0xFu;
    if (isr & (1u << 5)) {
        uint8_t b = (uint8_t)REG32(USART_RDR(USART3_BASE));
        if (link_rx_head - link_rx_tail < LINK_RX_BYTES) link_rx[link_rx_head++ % LINK_RX_BYTES] = b;
    }
    if ((isr & (1u << 7)) && (REG32(USART_CR1(USART3_BASE)) & (1u << 7))) {
        if (link_tx_tail != link_tx_head)
            REG32(USART_TDR(USART3_BASE)) = link_tx[link_tx_tail++ % LINK_TX_BYTES];
        else
            REG32(USART_CR1(USART3_BASE)) &= ~(1u << 7);  /* nothing left: TXEIE off */
    }
}

static int uart_write(const uint8_t *frame, size_t n)
{
    size_t i;
    if (LINK_TX_BYTES - (link_tx_head - link_tx_tail) < n) return 0;  /* whole frames only */
    for (i = 0; i < n; i++) link_tx[(link_tx_head + i) % LINK_TX_BYTES] = frame[i];
    __asm volatile("dmb" ::: "memory");
    link_tx_head += (uint32_t)n;
    REG32(USART_CR1(USART3_BASE)) |= 1u << 7;  /* TXEIE */
    return 1;
}

/* ---- USB-CDC on OTG_HS: clock, supply, pins, then sp_otg + sp_usb_cdc ------------------------
 * Kernel clock: HSI48 trimmed by the CRS to the host's 1 kHz start-of-frame (RM0468 CRS chapter:
 * SYNCSRC = USB SOF is the reset value), not PLL3 Q. Why: PLL1 runs the 550 MHz core (its Q,
 * 137.5 MHz, feeds SPI1) and cannot also give 48 MHz; PLL3 could (HSE 8 MHz / 4 x 240 / 10) but
 * ties USB to the NUCLEO's HSE, which comes from the ST-LINK's MCO, and costs a PLL; HSI48 + CRS
 * needs no crystal and meets the full-speed tolerance (USB 2.0 7.1.11: 12 Mb/s +-0.25 %) once
 * locked to SOF, on the NUCLEO and on a custom board alike. */
static void otg_mask(void) { REG32(NVIC_ICER((unsigned)OTG_HS_IRQn / 32u)) = 1u << (OTG_HS_IRQn % 32u); }
static void otg_unmask(void) { REG32(NVIC_ISER((unsigned)OTG_HS_IRQn / 32u)) = 1u << (OTG_HS_IRQn % 32u); }

static void delay_ms(uint32_t ms)
{
    uint64_t end = now_us(0) + 1000u * (uint64_t)ms;
    while (now_us(0) < end) {
    }
}

/* wait (bounded) until the bit is set; 0: it never came */
static int wait_set(uint32_t reg, uint32_t bit, uint32_t timeout_ms)
{
    uint64_t end = now_us(0) + 1000u * (uint64_t)timeout_ms;
    while (!(REG32(reg) & bit))
        if (now_us(0) > end) return 0;
    return 1;
}

/* 1: USB is up; 0: no VDD33USB or no HSI48 - USB stays off (its writes count as dropped) and
 * the UART link carries on */
static int usb_init(const uint8_t uid[12])
{
    sp_usb_hal_t hal = sp_otg_hal(&otg);
    REG32(PWR_CR3) |= 1u << 24; /* USB33DEN: VDD33USB (3V3 on the NUCLEO) level detector */
    if (!wait_set(PWR_CR3, 1u << 26, 100)) return 0; /* USB33RDY */
    REG32(RCC_CR) |= RCC_CR_HSI48ON;
    if (!wait_set(RCC_CR, RCC_CR_HSI48RDY, 10)) return 0;
    REG32(RCC_APB1HENR) |= 1u << 1; /* CRSEN */
    (void)REG32(RCC_APB1HENR);
    REG32(CRS_CR) |= (1u << 6) | (1u << 5); /* AUTOTRIMEN, CEN (sync source: USB SOF, reset value) */
    REG32(RCC_D2CCIP2R) = (REG32(RCC_D2CCIP2R) & ~(3u << 20)) | (3u << 20); /* USBSEL = hsi48_ck */
    REG32(RCC_AHB1ENR) |= 1u << 25; /* USB1OTGHSEN */
    (void)REG32(RCC_AHB1ENR);
    pin_af(GPIOA_BASE, 11, 10); /* OTG_HS DM */
    pin_af(GPIOA_BASE, 12, 10); /* OTG_HS DP */
    sp_usb_cdc_init(&usb, &hal, uid);
    sp_otg_init(&otg, &usb, delay_ms);
    return 1;
}

void OTG_HS_IRQHandler(void) { sp_otg_irq(&otg); }

/* the board stream goes to every enabled link; 1 = every enabled link that is open took the
 * whole frame (a USB port nobody opened is not a failure: sp_usb_cdc counts those drops) */
static int link_write(void *ctx, const uint8_t *frame, size_t n)
{
    int ok = 1;
    (void)ctx;
    if (LINK_OUTPUTS & LINK_UART) ok = uart_write(frame, n);
    if ((LINK_OUTPUTS & LINK_USB) && usb_up) {
        otg_mask();
        if (sp_usb_cdc_is_open(&usb)) {
            if (!sp_usb_cdc_write(&usb, frame, n)) ok = 0;
        } else {
            (void)sp_usb_cdc_write(&usb, frame, n); /* counted as tx_dropped_closed */
        }
        otg_unmask();
    }
    return ok;
}

static size_t usb_read(void *ctx, uint8_t *buf, size_t cap)
{
    size_t n;
    (void)ctx;
    if (!usb_up) return 0;
    otg_mask();
    n = sp_usb_cdc_read(&usb, buf, cap);
    otg_unmask();
    return n;
}

static size_t link_read(void *ctx, uint8_t *buf, size_t cap)
{
    size_t n = 0;
    (void)ctx;
    if (!(LINK_OUTPUTS & LINK_UART)) return 0; /* a link is used both ways or not at all */
    while (n < cap && link_rx_tail != link_rx_head) buf[n++] = link_rx[link_rx_tail++ % LINK_RX_BYTES];
    return n;
}

/* ---- SPI1: one 48-bit SCH16T frame = three 16-bit words under one CS ------------------------ */
static void spi_init(void)
{
    REG32(RCC_APB2ENR) |= 1u << 12;
    (void)REG32(RCC_APB2ENR);
    REG32(SPI_CR1(SPI1_BASE)) = 1u << 12;  /* SSI high (software NSS) */
    /* 16-bit data, baud = 137.5 MHz / 32 = 4.3 MHz (SCH16T: 0.095 ... 10.5 MHz) */
    REG32(SPI_CFG1(SPI1_BASE)) = (4u << 28) | 15u;
    /* master, mode 0 (CPOL 0, CPHA 0), MSB first, software NSS, keep pins driven */
    REG32(SPI_CFG2(SPI1_BASE)) = (1u << 31) | (1u << 26) | (1u << 22);
}

static uint64_t spi_transfer48(void *ctx, uint64_t mosi)
{
    uint64_t miso = 0;
    int i;
    volatile int gap;
    (void)ctx;
    REG32(GPIO_BSRR(GPIOD_BASE)) = 1u << (14 + 16);  /* CS low */
    REG32(SPI_CR2(SPI1_BASE)) = 3u;                   /* TSIZE: 3 words */
    REG32(SPI_CR1(SPI1_BASE)) |= 1u;                  /* SPE */
    REG32(SPI_CR1(SPI1_BASE)) |= 1u << 9;             /* CSTART */
    for (i = 2; i >= 0; i--) {
        while (!(REG32(SPI_SR(SPI1_BASE)) & (1u << 1))) { /* TXP */
        }
        REG16(SPI_TXDR(SPI1_BASE)) = (uint16_t)(mosi >> (16 * i));
        while (!(REG32(SPI_SR(SPI1_BASE)) & 1u)) { /* RXP */
        }
        miso = (miso << 16) | REG16(SPI_RXDR(SPI1_BASE));
    }
    while (!(REG32(SPI_SR(SPI1_BASE)) & (1u << 3))) { /* EOT */
    }
    REG32(SPI_IFCR(SPI1_BASE)) = (1u << 3) | (1u << 4);
    REG32(SPI_CR1(SPI1_BASE)) &= ~1u;
    REG32(GPIO_BSRR(GPIOD_BASE)) = 1u << 14;          /* CS high */
    for (gap = 0; gap < 200; gap++) { /* >= 750 ns before the next frame (data sheet Table 12) */
    }
    return miso;
}

/* ---- application ---------------------------------------------------------------------------- */
int main(void)
{
    sp_app_settings_t s;
    sp_app_hal_t hal;
    uint32_t uid[3];
    uint64_t led_next = 0;
    int i;
    clock_init();
    gpio_init();
    timebase_init();
    REG32(RCC_APB1LENR) |= (1u << 17) | (1u << 18);
    (void)REG32(RCC_APB1LENR);
    usart_init(USART2_BASE, RTS_BAUD, 1);
    usart_init(USART3_BASE, LINK_BAUD, 1);
    spi_init();
    sp_app_default_settings(&s);
    s.fusion = SP_APP_FUSION_ESKF;  /* geometry: compiled-in defaults until a link command sets it */
    s.rts_baud = RTS_BAUD;
    for (i = 0; i < 3; i++) uid[i] = REG32(UID_BASE + 4u * (uint32_t)i);
    memcpy(s.board_uid, uid, sizeof uid);
    s.boot_id = uid[0] ^ uid[1] ^ uid[2] ^ REG32(TIM_CNT(TIM2_BASE)); /* not the RNG: see docs */
    hal.spi.transfer = spi_transfer48;
    hal.spi.ctx = 0;
    hal.now_us = now_us;
    hal.link_write = link_write;
    hal.link_read = link_read;   /* commands on the UART ... */
    hal.link2_read = usb_read;   /* ... and on USB-CDC, each with its own frame decoder */
    hal.ctx = 0;
    if (sp_app_init(&app, &s, &hal) != SP_OK) {
        for (;;) { /* compiled-in settings rejected: LD1 stays off */
        }
    }
    irq_enable(USART2_IRQn, 0);  /* RS-232 first bytes: the highest priority (the time stamp) */
    irq_enable(USART3_IRQn, 2);
    usb_up = (LINK_OUTPUTS & LINK_USB) ? usb_init((const uint8_t *)uid) : 0;
    if (usb_up) irq_enable(OTG_HS_IRQn, 3);  /* below both UARTs */
    for (;;) {
        uint64_t t = now_us(0);
        sp_app_step(&app);
        if (t >= led_next) { /* 1 Hz heartbeat on LD1 */
            led_next = t + 500000u;
            REG32(GPIO_BSRR(GPIOB_BASE)) = (t / 500000u) % 2u ? 1u : 1u << 16;
        }
    }
}
