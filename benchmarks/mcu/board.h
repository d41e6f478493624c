/* board.h -- the MPS2 facts the harness uses (QEMU hw/arm/mps2.c; AN386 and AN500 alike).
 *
 * SYSCLK is 25 MHz on every MPS2 image; the two CMSDK APB timers at 0x40000000 and
 * 0x40001000 count it down (32 bits). Under `-icount shift=S` QEMU's virtual clock advances
 * 2^S ns per guest instruction, so a timer tick (40 ns) is 2^S / 40 instructions apart:
 * README.md, "Counting instructions".
 */
#ifndef MCU_BOARD_H
#define MCU_BOARD_H

#include <stdint.h>

#define MCU_SYSCLK_HZ 25000000u

/* CMSDK APB timer 0 (ARM DDI 0479, section 4.3) */
#define MCU_TIMER0_BASE 0x40000000u
#define MCU_TIMER_CTRL (*(volatile uint32_t *)(MCU_TIMER0_BASE + 0x00u))
#define MCU_TIMER_VALUE (*(volatile uint32_t *)(MCU_TIMER0_BASE + 0x04u))
#define MCU_TIMER_RELOAD (*(volatile uint32_t *)(MCU_TIMER0_BASE + 0x08u))
#define MCU_TIMER_CTRL_ENABLE 1u

/* CMSDK APB dual timer, its first counter (ARM DDI 0479, section 4.4): 32 bits, SYSCLK / 256,
   free-running. It counts what timer 0 cannot: timer 0 wraps after 2^32 ticks (172 s of
   virtual time, 167.8 M instructions at shift 10); this one after 256 times that. */
#define MCU_DUAL_BASE 0x40002000u
#define MCU_DUAL_LOAD (*(volatile uint32_t *)(MCU_DUAL_BASE + 0x00u))
#define MCU_DUAL_VALUE (*(volatile uint32_t *)(MCU_DUAL_BASE + 0x04u))
#define MCU_DUAL_CTRL (*(volatile uint32_t *)(MCU_DUAL_BASE + 0x08u))
#define MCU_DUAL_CTRL_FREE_32_DIV256 0x8Au   /* enable, free-running, prescale 256, 32 bits, no IRQ */
#define MCU_DUAL_PRESCALE 256u

/* System control block and the debug blocks of ARMv7-M (ARM DDI 0403) */
#define MCU_SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)   /* coprocessor access */
#define MCU_SCB_CFSR (*(volatile uint32_t *)0xE000ED28u)    /* configurable fault status */
#define MCU_SCB_HFSR (*(volatile uint32_t *)0xE000ED2Cu)    /* hard fault status */
#define MCU_SCB_MMFAR (*(volatile uint32_t *)0xE000ED34u)   /* memory-management fault address */
#define MCU_SCB_BFAR (*(volatile uint32_t *)0xE000ED38u)    /* bus fault address */
#define MCU_SCB_SHCSR (*(volatile uint32_t *)0xE000ED24u)   /* system handler control and state */
#define MCU_MPU_CTRL (*(volatile uint32_t *)0xE000ED94u)    /* PMSAv7 MPU */
#define MCU_MPU_RNR (*(volatile uint32_t *)0xE000ED98u)
#define MCU_MPU_RBAR (*(volatile uint32_t *)0xE000ED9Cu)
#define MCU_MPU_RASR (*(volatile uint32_t *)0xE000EDA0u)
#define MCU_DEMCR (*(volatile uint32_t *)0xE000EDFCu)       /* debug exception and monitor */
#define MCU_DWT_CTRL (*(volatile uint32_t *)0xE0001000u)
#define MCU_DWT_CYCCNT (*(volatile uint32_t *)0xE0001004u)
#define MCU_SYST_CSR (*(volatile uint32_t *)0xE000E010u)    /* SysTick control and status */
#define MCU_SYST_RVR (*(volatile uint32_t *)0xE000E014u)    /* SysTick reload */
#define MCU_SYST_CVR (*(volatile uint32_t *)0xE000E018u)    /* SysTick current value */

/* Start timer 0 and the dual timer's coarse counter free-running from 0xFFFFFFFF (no interrupt). */
static inline void mcu_timer_start(void)
{
    MCU_TIMER_CTRL = 0u;
    MCU_TIMER_RELOAD = 0xFFFFFFFFu;
    MCU_TIMER_VALUE = 0xFFFFFFFFu;
    MCU_TIMER_CTRL = MCU_TIMER_CTRL_ENABLE;
    MCU_DUAL_CTRL = 0u;
    MCU_DUAL_LOAD = 0xFFFFFFFFu;
    MCU_DUAL_CTRL = MCU_DUAL_CTRL_FREE_32_DIV256;
}

/* One read of the down-counter; the empty asm keeps the compiler from moving code across it. */
static inline uint32_t mcu_timer_now(void)
{
    uint32_t v;
    __asm__ volatile("" ::: "memory");
    v = MCU_TIMER_VALUE;
    __asm__ volatile("" ::: "memory");
    return v;
}

/* Ticks elapsed from the read `early` to the read `late` (the counter runs down, wraps). */
static inline uint32_t mcu_ticks(uint32_t early, uint32_t late) { return early - late; }

/* One read of the coarse counter (SYSCLK / 256), taken outside the exact bracket. */
static inline uint32_t mcu_coarse_now(void)
{
    uint32_t v;
    __asm__ volatile("" ::: "memory");
    v = MCU_DUAL_VALUE;
    __asm__ volatile("" ::: "memory");
    return v;
}

/* The exact tick count of a bracket: timer 0's `fine` ticks (exact modulo 2^32) plus the
   multiple of 2^32 the coarse counter's `coarse` ticks (x 256, read just outside) call for. */
static inline uint64_t mcu_unwrap(uint32_t fine, uint32_t coarse)
{
    uint64_t approx = (uint64_t)coarse * MCU_DUAL_PRESCALE;
    uint64_t wraps = approx > fine ? (approx - fine + 0x80000000u) >> 32 : 0u;
    return ((uint64_t)wraps << 32) + fine;
}

/* Startup facts for the harness (startup.c) */
extern uint32_t mcu_stack_used(void);      /* bytes of the stack ever written (high-water) */
extern uint32_t mcu_stack_size(void);
extern uint32_t mcu_heap_used(void);       /* sbrk high-water (bytes) */
extern uint32_t mcu_heap_size(void);

#endif /* MCU_BOARD_H */
