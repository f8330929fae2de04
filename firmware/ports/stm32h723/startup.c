/* startup.c - STM32H723 reset and vector table (ARMv7-M: entry 0 the initial SP, entry 1 the
 * reset handler, 15 system exceptions, then the device IRQs of stm32h723xx.h up to TIM24 = 162).
 * Reset: FPU on (CPACR CP10/CP11, before any FP instruction), VTOR to this table, copy .data,
 * zero .bss, then main(). Unused interrupts land in Default_Handler, which stops. */
#include <stdint.h>

#include "h723_regs.h"

#define N_IRQ 163

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern int main(void);

void Reset_Handler(void);
void Default_Handler(void);
void TIM2_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));
void USART2_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));
void USART3_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));
void OTG_HS_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));

__attribute__((naked, noreturn)) void Reset_Handler(void)
{
    __asm volatile(
        "ldr r0, =0xE000ED88\n" /* SCB->CPACR: CP10, CP11 full access */
        "ldr r1, [r0]\n"
        "orr r1, r1, #(0xF << 20)\n"
        "str r1, [r0]\n"
        "dsb\n"
        "isb\n"
        "b h723_start_c\n");
}

__attribute__((noreturn, used)) void h723_start_c(void);
__attribute__((noreturn, used)) void h723_start_c(void)
{
    extern const uintptr_t h723_vectors[];
    uint32_t *src = &_sidata, *dst = &_sdata;
    REG32(SCB_VTOR) = (uint32_t)(uintptr_t)h723_vectors;
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss; dst++) *dst = 0u;
    (void)main();
    for (;;) {
    }
}

void Default_Handler(void)
{
    for (;;) { /* an unexpected exception: stop here (visible to a debugger) */
    }
}

void _init(void);
void _fini(void);
void _init(void) {}
void _fini(void) {}

#define V(f) ((uintptr_t)(f))
__attribute__((section(".isr_vector"), used)) const uintptr_t h723_vectors[16 + N_IRQ] = {
    [0] = (uintptr_t)&_estack,
    [1] = V(Reset_Handler),
    [2] = V(Default_Handler),  /* NMI */
    [3] = V(Default_Handler),  /* HardFault */
    [4] = V(Default_Handler),  /* MemManage */
    [5] = V(Default_Handler),  /* BusFault */
    [6] = V(Default_Handler),  /* UsageFault */
    [11] = V(Default_Handler), /* SVCall */
    [12] = V(Default_Handler), /* DebugMonitor */
    [14] = V(Default_Handler), /* PendSV */
    [15] = V(Default_Handler), /* SysTick */
    [16 + TIM2_IRQn] = V(TIM2_IRQHandler),
    [16 + USART2_IRQn] = V(USART2_IRQHandler),
    [16 + USART3_IRQn] = V(USART3_IRQHandler),
    [16 + OTG_HS_IRQn] = V(OTG_HS_IRQHandler),
};
