/* bench_m7.c - instructions per IMU sample of the ESKF and the ACF on the Cortex-M7 build, run
 * under qemu-system-arm -M mps2-an500 -icount shift=0 (one instruction = 1 ns of virtual time;
 * QEMU has no cycle model, so these are instruction counts, not cycles). Time is read from the
 * SysTick counter (24 bit, processor clock), calibrated against a loop of known length.
 * Input: the pole recording of core/tests/vectors/eskf_pole.h (700 samples at 100 Hz, 35 RTS).
 * Prints the figures; it is a benchmark, not a test (make -C firmware bench-m7). */
#include <stdint.h>
#include <stdio.h>

#include "sp_acf.h"
#include "sp_eskf.h"
#include "vectors/eskf_pole.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

static sp_eskf_t F;
static sp_acf_t A;

static void systick_start(void)
{
    SYST_RVR = 0x00FFFFFFu;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* enable, processor clock, no interrupt */
    while (SYST_CVR == 0u) { /* the first tick reloads from RVR */
    }
}

static uint32_t ticks(void) { return 0x00FFFFFFu - (SYST_CVR & 0x00FFFFFFu); }

/* 2 instructions per iteration (subs, bne) */
static void known_loop(uint32_t n)
{
    __asm volatile("1: subs %0, %0, #1\n bne 1b\n" : "+r"(n) : : "cc");
}

static void sample(int k, double g[3], double a[3])
{
    int i;
    for (i = 0; i < 3; i++) {
        g[i] = (double)v_imu[k][i] * V_GYRO_LSB;
        a[i] = (double)v_imu[k][3 + i] * V_ACCEL_LSB;
    }
}

int main(void)
{
    sp_eskf_settings_t s;
    sp_acf_settings_t as;
    double g[3], a[3], per_tick;
    uint32_t t0, t1, t_eskf, t_acf;
    int k, j = 0;
    const uint32_t n_loop = 2000000u;
    systick_start();
    t0 = ticks();
    known_loop(n_loop);
    t1 = ticks();
    per_tick = 2.0 * n_loop / (double)(t1 - t0);
    sp_eskf_default_settings(&s);
    s.calibration.n_samples = V_CAL_SAMPLES;
    (void)sp_eskf_init(&F, &s, v_lever_prism, v_lever_poi);
    systick_start();
    t0 = ticks();
    for (k = 0; k < V_N; k++) {
        sample(k, g, a);
        (void)sp_eskf_update_imu(&F, V_T0 + k * V_DT, g, a);
        while (j < V_N_RTS && v_rts[j][5] <= (double)k) {
            (void)sp_eskf_update_rts(&F, v_rts[j][0], v_rts[j][1], v_rts[j][2], v_rts[j][3],
                                     v_rts[j][4], v_helmert_scale, v_helmert_R, v_helmert_t, 0);
            j++;
        }
    }
    t_eskf = ticks() - t0;
    sp_acf_default_settings(&as);
    as.calibration_samples = V_CAL_SAMPLES;
    (void)sp_acf_init(&A, &as);
    systick_start();
    t0 = ticks();
    for (k = 0; k < V_N; k++) {
        sample(k, g, a);
        (void)sp_acf_update(&A, V_T0 + k * V_DT, g, a);
    }
    t_acf = ticks() - t0;
    printf("bench_m7: QEMU -icount shift=0, %.1f instructions per SysTick tick (calibrated)\n",
           per_tick);
    printf("bench_m7: ESKF %.0f instructions per IMU sample (%d samples, %d RTS epochs, "
           "ready %d)\n", per_tick * t_eskf / V_N, V_N, j, (int)sp_eskf_ready(&F));
    printf("bench_m7: ACF  %.0f instructions per IMU sample (%d samples, ready %d)\n",
           per_tick * t_acf / V_N, V_N, (int)A.ready);
    printf("bench_m7: 0 failed\n");
    return 0;
}
