/* startup.c -- bare-metal start of the MPS2 images: vector table, reset, faults, heap.
 *
 * Reset: enable the FPU (CPACR, before any floating-point instruction), copy .data from
 * its load address, zero .bss, paint the stack below the running frame with a pattern (the
 * high-water is the deepest word no longer holding it), make the flash region read-only
 * with the MPU, then main(); its return value is the exit code of QEMU (semihosting). A
 * fault reports its registers and exits with 70. The symbols come from sections.ld.
 *
 * Why the MPU: QEMU's "flash" at 0x0 is RAM, so a store through a NULL pointer (say, an
 * unchecked malloc's when the heap runs out) would silently overwrite the vector table and
 * code. Real flash refuses plain stores; with the region read-only such a store faults here
 * too, and the report says so.
 */
#include <errno.h>
#include <stddef.h>
#include <stdint.h>

#include "board.h"
#include "semihost.h"

#define STACK_PAINT 0xA5C3E1F0u

extern uint32_t __data_start[], __data_end[], __data_load[];
extern uint32_t __bss_start[], __bss_end[];
extern uint32_t __heap_start[], __heap_end[];
extern uint32_t __stack_bottom[], __stack_top[];
extern uint32_t __flash_start[], __flash_size[];

int main(void);
void reset_handler(void);
void fault_handler(void);
void default_handler(void);

static char *heap_brk;       /* current break (0 before the first _sbrk) */
static char *heap_high;      /* highest break ever */
static uint32_t heap_refused; /* _sbrk requests refused: malloc returned NULL */

/* Region 0: the flash, read-only (AP = 0b110), executable; elsewhere the default map. */
static void protect_flash(void)
{
    uint32_t size = (uint32_t)(uintptr_t)__flash_size;   /* a power of two, base aligned to it */
    MCU_MPU_RNR = 0u;
    MCU_MPU_RBAR = (uint32_t)(uintptr_t)__flash_start;
    MCU_MPU_RASR = (0x6u << 24) | (1u << 17) | ((uint32_t)(__builtin_ctz(size) - 1) << 1) | 1u;
    MCU_SCB_SHCSR |= 1u << 16;                             /* MemManage faults: their own vector */
    MCU_MPU_CTRL = (1u << 2) | 1u;                        /* PRIVDEFENA, ENABLE */
    __asm__ volatile("dsb\n\tisb" ::: "memory");
}

void reset_handler(void)
{
    uint32_t *src, *dst;
    volatile uint32_t *paint;
    uint32_t here;
    MCU_SCB_CPACR |= 0xFu << 20;   /* CP10, CP11: full access (the FPU) */
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    for (src = __data_load, dst = __data_start; dst < __data_end;) *dst++ = *src++;
    for (dst = __bss_start; dst < __bss_end;) *dst++ = 0u;
    __asm__ volatile("mov %0, sp" : "=r"(here));
    for (paint = __stack_bottom; (uint32_t)(uintptr_t)paint < here - 64u;) *paint++ = STACK_PAINT;
    protect_flash();
    sh_exit(main());
}

uint32_t mcu_stack_size(void) { return (uint32_t)((char *)__stack_top - (char *)__stack_bottom); }

uint32_t mcu_stack_used(void)
{
    const uint32_t *p = __stack_bottom;
    while (p < __stack_top && *p == STACK_PAINT) p++;
    return (uint32_t)((const char *)__stack_top - (const char *)p);
}

uint32_t mcu_heap_size(void) { return (uint32_t)((char *)__heap_end - (char *)__heap_start); }

uint32_t mcu_heap_used(void) { return heap_high ? (uint32_t)(heap_high - (char *)__heap_start) : 0u; }

/* newlib's malloc grows its pool here: the region between .bss and the stack */
void *_sbrk(ptrdiff_t incr);
void *_sbrk(ptrdiff_t incr)
{
    char *old;
    if (heap_brk == NULL) heap_brk = heap_high = (char *)__heap_start;
    if (incr > (char *)__heap_end - heap_brk || incr < (char *)__heap_start - heap_brk) {
        heap_refused++;
        errno = ENOMEM;
        return (void *)-1;
    }
    old = heap_brk;
    heap_brk += incr;
    if (heap_brk > heap_high) heap_high = heap_brk;
    return old;
}

static void put_hex(char *out, uint32_t v)
{
    int i;
    for (i = 0; i < 8; i++) out[i] = "0123456789abcdef"[(v >> (28 - 4 * i)) & 0xFu];
}

/* r0: the stacked frame (r0-r3, r12, lr, pc, xpsr) of the faulting code (MSP only here) */
void fault_report(const uint32_t *frame);
void fault_report(const uint32_t *frame)
{
    static char msg[] = "harness: fault pc=........ lr=........ cfsr=........ hfsr=........ "
                        "mmfar=........ bfar=........\n";
    put_hex(msg + 18, frame[6]);
    put_hex(msg + 30, frame[5]);
    put_hex(msg + 44, MCU_SCB_CFSR);
    put_hex(msg + 58, MCU_SCB_HFSR);
    put_hex(msg + 73, MCU_SCB_MMFAR);
    put_hex(msg + 87, MCU_SCB_BFAR);
    sh_write0(msg);
    if (heap_refused) sh_write0("harness: the heap ran out before the fault (malloc returned NULL)\n");
    sh_exit(70);
}

__attribute__((naked)) void fault_handler(void)
{
    __asm__ volatile("mrs r0, msp\n\tb fault_report");
}

void default_handler(void)
{
    sh_write0("harness: unexpected interrupt\n");
    sh_exit(71);
}

/* ARMv7-M vector table: initial SP, 15 system exceptions, the 32 IRQs of the MPS2 images */
__attribute__((section(".isr_vector"), used)) static void (*const vectors[16 + 32])(void) = {
    (void (*)(void))(uintptr_t)__stack_top,
    reset_handler,
    default_handler,  /* NMI */
    fault_handler,    /* HardFault */
    fault_handler,    /* MemManage */
    fault_handler,    /* BusFault */
    fault_handler,    /* UsageFault */
    0, 0, 0, 0,
    default_handler,  /* SVCall */
    default_handler,  /* DebugMonitor */
    0,
    default_handler,  /* PendSV */
    default_handler,  /* SysTick */
    [16 ... 47] = default_handler,
};
