/* calib.c -- the calibration loop and its timed brackets (calib.h). */
#include "calib.h"

#include "board.h"

__attribute__((naked, noinline)) void mcu_calib_loop(uint32_t n)
{
    (void)n;
    __asm__ volatile(
        "1:\n\t"
        "subs r0, r0, #1\n\t"
        "bne 1b\n\t"
        "bx lr\n\t");
}

__attribute__((noinline)) uint32_t mcu_calib_ticks(uint32_t n)
{
    uint32_t t0 = mcu_timer_now();
    mcu_calib_loop(n);
    return mcu_ticks(t0, mcu_timer_now());
}

__attribute__((noinline)) uint64_t mcu_calib_ticks_wide(uint32_t n)
{
    uint32_t c0 = mcu_coarse_now(), f0 = mcu_timer_now(), f1, c1;
    mcu_calib_loop(n);
    f1 = mcu_timer_now();
    c1 = mcu_coarse_now();
    return mcu_unwrap(mcu_ticks(f0, f1), c0 - c1);
}

__attribute__((noinline)) uint32_t mcu_calib_coarse(uint32_t n)
{
    uint32_t c0 = mcu_coarse_now();
    mcu_calib_loop(n);
    return c0 - mcu_coarse_now();
}

__attribute__((noinline)) uint32_t mcu_bracket_ticks(void)
{
    uint32_t t0 = mcu_timer_now();
    return mcu_ticks(t0, mcu_timer_now());
}
