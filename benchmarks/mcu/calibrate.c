/* calibrate.c -- the timer against loops of known instruction counts, and the other counters.
 *
 * Command line (semihosting): calibrate OUTPUT [dwt]. Writes text lines "name value":
 *   loop_N_timer    CMSDK timer 0 ticks of mcu_calib_loop(N) (2 N + 1 instructions), for
 *                   several N, bracketed exactly as harness.c brackets a step
 *   bracket_timer   ticks of two adjacent timer reads
 *   loop_N_coarse   the dual timer's ticks (SYSCLK / 256) of the same loop
 *   loop_N_wide     timer 0 unwrapped with the coarse counter, for a loop of more
 *                   instructions (200 M) than timer 0 counts before it wraps (167.8 M)
 *   loop_N_systick  the same loop timed by SysTick on the processor clock (24 bits)
 *   loop_N_systick_ref  ... on SysTick's reference clock (if the core has one)
 * With "dwt" it enables DWT_CYCCNT and reads it around a loop: a core without the DWT
 * (QEMU models none) faults, and startup.c reports the fault (exit code 70).
 */
#include <stdint.h>
#include <string.h>

#include "board.h"
#include "calib.h"
#include "semihost.h"

static const uint32_t loops[] = {1, 10, 100, 1000, 10000, 100000, 1000000, 4000000};
static int out = -1;

static void put_line(const char *name, uint32_t n, const char *suffix, uint64_t value)
{
    char buf[96], digits[24];
    int len = 0, d = 0;
    uint64_t v;
    while (*name) buf[len++] = *name++;
    if (n != 0u) {
        buf[len++] = '_';
        v = n;
        do digits[d++] = (char)('0' + v % 10u); while ((v /= 10u) != 0u);
        while (d) buf[len++] = digits[--d];
    }
    while (*suffix) buf[len++] = *suffix++;
    buf[len++] = ' ';
    v = value;
    do digits[d++] = (char)('0' + (int)(v % 10u)); while ((v /= 10u) != 0u);
    while (d) buf[len++] = digits[--d];
    buf[len++] = '\n';
    (void)sh_write(out, buf, (size_t)len);
}

__attribute__((noinline)) static uint32_t systick_ticks(uint32_t n)
{
    uint32_t t0 = MCU_SYST_CVR;
    mcu_calib_loop(n);
    return (t0 - MCU_SYST_CVR) & 0xFFFFFFu;
}

__attribute__((noinline)) static uint32_t dwt_cycles(uint32_t n)
{
    uint32_t t0 = MCU_DWT_CYCCNT;
    mcu_calib_loop(n);
    return MCU_DWT_CYCCNT - t0;
}

int main(void)
{
    static char line[512];
    char *p, *arg[3] = {0, 0, 0};
    int n = 0;
    unsigned i;
    if (sh_cmdline(line, sizeof line) != 0) return 2;
    for (p = line; *p && n < 3;) {   /* program OUTPUT [dwt] */
        while (*p == ' ') p++;
        if (!*p) break;
        arg[n++] = p;
        while (*p && *p != ' ') p++;
        if (*p) *p++ = '\0';
    }
    if (n < 2 || (out = sh_open(arg[1], SH_MODE_WB)) < 0) return 2;
    mcu_timer_start();
    put_line("bracket_timer", 0u, "", mcu_bracket_ticks());
    for (i = 0; i < sizeof loops / sizeof loops[0]; i++) put_line("loop", loops[i], "_timer", mcu_calib_ticks(loops[i]));
    for (i = 5; i < sizeof loops / sizeof loops[0]; i++) put_line("loop", loops[i], "_coarse", mcu_calib_coarse(loops[i]));
    put_line("loop", 100000000u, "_wide", mcu_calib_ticks_wide(100000000u));   /* 200 M instructions */
    put_line("wrapped", 100000000u, "_timer", mcu_calib_ticks(100000000u));   /* timer 0 alone: wrapped */
    MCU_SYST_RVR = 0xFFFFFFu;
    MCU_SYST_CVR = 0u;
    MCU_SYST_CSR = 0x5u;   /* enable, processor clock, no interrupt */
    for (i = 0; i < 5; i++) put_line("loop", loops[i], "_systick", systick_ticks(loops[i]));
    MCU_SYST_CSR = 0x1u;   /* enable, reference clock */
    for (i = 0; i < 5; i++) put_line("loop", loops[i], "_systick_ref", systick_ticks(loops[i]));
    MCU_SYST_CSR = 0u;
    if (n == 3 && strcmp(arg[2], "dwt") == 0) {
        MCU_DEMCR |= 1u << 24;   /* TRCENA */
        MCU_DWT_CTRL |= 1u;      /* CYCCNTENA */
        for (i = 0; i < 5; i++) put_line("loop", loops[i], "_dwt", dwt_cycles(loops[i]));
    }
    sh_close(out);
    return 0;
}
