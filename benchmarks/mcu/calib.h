/* calib.h -- a loop of a known instruction count (calib.c), to calibrate the timer. */
#ifndef MCU_CALIB_H
#define MCU_CALIB_H

#include <stdint.h>

/* Executes exactly 2 n + 1 instructions (n >= 1): n times `subs; bne`, then `bx lr`. */
void mcu_calib_loop(uint32_t n);

/* Timer ticks of one call mcu_calib_loop(n), bracketed as a step is (harness.c). */
uint32_t mcu_calib_ticks(uint32_t n);
/* mcu_calib_ticks past timer 0's wrap: unwrapped with the coarse counter (board.h). */
uint64_t mcu_calib_ticks_wide(uint32_t n);
/* Coarse-counter ticks (SYSCLK / 256) of mcu_calib_loop(n). */
uint32_t mcu_calib_coarse(uint32_t n);
/* Timer ticks between two adjacent reads: the bracket's own cost. */
uint32_t mcu_bracket_ticks(void);

#endif /* MCU_CALIB_H */
