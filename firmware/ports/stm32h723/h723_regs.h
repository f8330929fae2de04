/* h723_regs.h - the STM32H723 registers this port touches, as base + offset, written from ST
 * RM0468 Rev 3 (STM32H723/733, H725/735, H730 reference manual): RCC section 8, PWR section 6,
 * FLASH section 4, GPIO section 12, TIM2/5 section 39, USART section 52, SPI section 53, CRS and
 * OTG_HS (their own chapters; OTG_HS registers in sp_otg.h); base
 * addresses and IRQ numbers as ST's CMSIS device header stm32h723xx.h; core registers from the
 * ARMv7-M Architecture Reference Manual (SCB, NVIC). No vendor header or HAL is used.
 * NOT RUN ON HARDWARE: see docs/firmware.md. */
#ifndef H723_REGS_H
#define H723_REGS_H

#include <stdint.h>

#define REG32(addr) (*(volatile uint32_t *)(uintptr_t)(addr))
#define REG16(addr) (*(volatile uint16_t *)(uintptr_t)(addr))

/* base addresses (stm32h723xx.h) */
#define RCC_BASE 0x58024400u
#define PWR_BASE 0x58024800u
#define FLASH_R_BASE 0x52002000u
#define GPIOA_BASE 0x58020000u
#define GPIOB_BASE 0x58020400u
#define GPIOD_BASE 0x58020C00u
#define TIM2_BASE 0x40000000u
#define USART2_BASE 0x40004400u
#define USART3_BASE 0x40004800u
#define SPI1_BASE 0x40013000u
#define UID_BASE 0x1FF1E800u
#define CRS_BASE 0x40008400u
#define OTG_HS_BASE 0x40040000u  /* USB1_OTG_HS_PERIPH_BASE; registers in sp_otg.h */
#define SCB_CPACR 0xE000ED88u
#define SCB_VTOR 0xE000ED08u
#define NVIC_ISER(n) (0xE000E100u + 4u * (n))
#define NVIC_ICER(n) (0xE000E180u + 4u * (n))
#define NVIC_IPR(n) (0xE000E400u + (n))

/* IRQ numbers (stm32h723xx.h IRQn_Type) */
#define TIM2_IRQn 28
#define USART2_IRQn 38
#define USART3_IRQn 39
#define SPI1_IRQn 35
#define OTG_HS_IRQn 77

/* RCC (RM0468 8.7) */
#define RCC_CR (RCC_BASE + 0x00u)
#define RCC_CR_HSI48ON (1u << 12)
#define RCC_CR_HSI48RDY (1u << 13)
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_HSEBYP (1u << 18)
#define RCC_CR_PLL1ON (1u << 24)
#define RCC_CR_PLL1RDY (1u << 25)
#define RCC_CFGR (RCC_BASE + 0x10u)      /* SW [2:0], SWS [5:3]; 3 = PLL1 */
#define RCC_D1CFGR (RCC_BASE + 0x18u)    /* HPRE [3:0], D1PPRE [6:4], D1CPRE [11:8] */
#define RCC_D2CFGR (RCC_BASE + 0x1Cu)    /* D2PPRE1 [6:4], D2PPRE2 [10:8] */
#define RCC_D3CFGR (RCC_BASE + 0x20u)    /* D3PPRE [6:4] */
#define RCC_PLLCKSELR (RCC_BASE + 0x28u) /* PLLSRC [1:0] (2 = HSE), DIVM1 [9:4] */
#define RCC_PLLCFGR (RCC_BASE + 0x2Cu)   /* PLL1FRACEN 0, PLL1VCOSEL 1, PLL1RGE [3:2], DIVP1EN 16.. */
#define RCC_PLL1DIVR (RCC_BASE + 0x30u)  /* N-1 [8:0], P-1 [15:9], Q-1 [22:16], R-1 [30:24] */
#define RCC_D2CCIP2R (RCC_BASE + 0x54u)  /* USBSEL [21:20]: 01 pll1_q, 10 pll3_q, 11 hsi48 */
#define RCC_AHB1ENR (RCC_BASE + 0xD8u)   /* USB1OTGHSEN 25 */
#define RCC_APB1HENR (RCC_BASE + 0xECu)  /* CRSEN 1 */
#define RCC_AHB4ENR (RCC_BASE + 0xE0u)   /* GPIOxEN: A 0, B 1, C 2, D 3, E 4 */
#define RCC_APB1LENR (RCC_BASE + 0xE8u)  /* TIM2EN 0, USART2EN 17, USART3EN 18 */
#define RCC_APB2ENR (RCC_BASE + 0xF0u)   /* SPI1EN 12 */
#define RCC_RSR (RCC_BASE + 0xD0u)       /* reset flags */

/* PWR (RM0468 6.8) */
#define PWR_CSR1 (PWR_BASE + 0x04u)      /* ACTVOSRDY 13 */
#define PWR_CR3 (PWR_BASE + 0x0Cu)       /* BYPASS 0, LDOEN 1, USB33DEN 24, USBREGEN 25, USB33RDY 26 */
#define PWR_D3CR (PWR_BASE + 0x18u)      /* VOSRDY 13, VOS [15:14]: 00 = VOS0 on the H72x */

/* FLASH (RM0468 4.9) */
#define FLASH_ACR (FLASH_R_BASE + 0x00u) /* LATENCY [3:0], WRHIGHFREQ [5:4] */

/* CRS (RM0468 clock recovery system): CR CEN 5, AUTOTRIMEN 6; CFGR reset value 0x2022BB7F =
 * SYNCSRC 10 (USB SOF), FELIM 0x22, RELOAD 47999 (48 MHz / 1 kHz - 1) */
#define CRS_CR (CRS_BASE + 0x00u)
#define CRS_CFGR (CRS_BASE + 0x04u)

/* GPIO (RM0468 12.4) */
#define GPIO_MODER(b) ((b) + 0x00u)
#define GPIO_OSPEEDR(b) ((b) + 0x08u)
#define GPIO_PUPDR(b) ((b) + 0x0Cu)
#define GPIO_BSRR(b) ((b) + 0x18u)
#define GPIO_AFRL(b) ((b) + 0x20u)
#define GPIO_AFRH(b) ((b) + 0x24u)

/* TIM2 (RM0468 39.4) */
#define TIM_CR1(b) ((b) + 0x00u)         /* CEN 0, URS 2 */
#define TIM_DIER(b) ((b) + 0x0Cu)        /* UIE 0 */
#define TIM_SR(b) ((b) + 0x10u)          /* UIF 0 */
#define TIM_EGR(b) ((b) + 0x14u)         /* UG 0 */
#define TIM_CNT(b) ((b) + 0x24u)
#define TIM_PSC(b) ((b) + 0x28u)
#define TIM_ARR(b) ((b) + 0x2Cu)

/* USART (RM0468 52.8) */
#define USART_CR1(b) ((b) + 0x00u)       /* UE 0, RE 2, TE 3, RXNEIE 5, TXEIE 7 */
#define USART_CR3(b) ((b) + 0x08u)       /* EIE 0 */
#define USART_BRR(b) ((b) + 0x0Cu)
#define USART_ISR(b) ((b) + 0x1Cu)       /* PE 0, FE 1, NE 2, ORE 3, RXNE 5, TXE 7 */
#define USART_ICR(b) ((b) + 0x20u)       /* PECF 0, FECF 1, NECF 2, ORECF 3 */
#define USART_RDR(b) ((b) + 0x24u)
#define USART_TDR(b) ((b) + 0x28u)

/* SPI (RM0468 53.11) */
#define SPI_CR1(b) ((b) + 0x00u)         /* SPE 0, CSTART 9, SSI 12 */
#define SPI_CR2(b) ((b) + 0x04u)         /* TSIZE [15:0] */
#define SPI_CFG1(b) ((b) + 0x08u)        /* DSIZE [4:0] = bits - 1, MBR [30:28] */
#define SPI_CFG2(b) ((b) + 0x0Cu)        /* MASTER 22, CPHA 24, CPOL 25, SSM 26, AFCNTR 31 */
#define SPI_SR(b) ((b) + 0x14u)          /* RXP 0, TXP 1, EOT 3, TXTF 4 */
#define SPI_IFCR(b) ((b) + 0x18u)        /* EOTC 3, TXTFC 4 */
#define SPI_TXDR(b) ((b) + 0x20u)
#define SPI_RXDR(b) ((b) + 0x30u)

#endif /* H723_REGS_H */
