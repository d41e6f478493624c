/* harness.c -- run an exported bankc library on a trace and count each step's instructions.
 *
 * Build with -DBKC_PREFIX=<prefix> (the export's prefix); the header is "<prefix>.h". The
 * harness relies on the library's <prefix>_real, _settings, _workspace, _result (fields u,
 * status, controller, iterations), _default_settings, _init (0 on success), _step and
 * _step_thrust; nothing else, so a library without malloc plugs in unchanged.
 *
 * Command line (semihosting): harness INPUT OUTPUT. Little-endian files, reals in the
 * library's type (R = sizeof(<prefix>_real), 8 or 4 bytes); README.md, "Trace files":
 *   INPUT   header  "BKCI", u32 version (1), u32 R, u32 records
 *           record  R x[6], R x_ref[6], R thrust, u32 flags (bit 0: no thrust: <prefix>_step)
 *   OUTPUT  header  "BKCO", u32 version (1), u32 R, u32 records
 *           record  R u[3], i32 status, i32 controller, i32 iterations, u32 instructions,
 *                   u64 ticks
 *           trailer "BKCS" and the u32 fields of write_summary()
 * Exit code: 0 done, 2 bad command line or input, 3 init failed (the summary is written),
 * 4 output not written, 70 a fault, 71 an unexpected interrupt (startup.c).
 */
#include <stdint.h>
#include <string.h>

#include "board.h"
#include "calib.h"
#include "semihost.h"

#ifndef BKC_PREFIX
#error "define BKC_PREFIX, the prefix of the exported library (e.g. -DBKC_PREFIX=tuned)"
#endif
#define MCU_STR2(x) #x
#define MCU_STR(x) MCU_STR2(x)
#define MCU_CAT2(a, b) a##b
#define MCU_CAT(a, b) MCU_CAT2(a, b)
#define LIB(name) MCU_CAT(BKC_PREFIX, MCU_CAT(_, name))
#include MCU_STR(BKC_PREFIX.h)

typedef LIB(real) real_t;

#define FORMAT_VERSION 1u
#define IN_RECORD (13 * sizeof(real_t) + 4)
#define FLAG_NO_THRUST 1u
#define CALIB_SHORT 1000u        /* the two calibration loops: 2 n + 1 instructions each */
#define CALIB_LONG 1001000u

static LIB(workspace) ws;        /* the controller's memory: static, as in flight code */
static unsigned char out_buf[4096];
static uint32_t out_fill;
static int out_handle = -1, out_failed;

static void put_u32(unsigned char *p, uint32_t v) { memcpy(p, &v, 4); }   /* little-endian core */
static uint32_t get_u32(const unsigned char *p)
{
    uint32_t v;
    memcpy(&v, p, 4);
    return v;
}

static void out_flush(void)
{
    if (out_fill && sh_write(out_handle, out_buf, out_fill) != 0) out_failed = 1;
    out_fill = 0;
}

static void out_put(const void *data, uint32_t n)
{
    if (out_fill + n > sizeof out_buf) out_flush();
    memcpy(out_buf + out_fill, data, n);
    out_fill += n;
}

static void out_u32(uint32_t v)
{
    unsigned char b[4];
    put_u32(b, v);
    out_put(b, 4);
}

/* the two arguments after the program name */
static int parse_cmdline(char *line, char **in, char **out)
{
    char *tok[3];
    int n = 0;
    char *p = line;
    while (*p && n < 3) {
        while (*p == ' ') p++;
        if (!*p) break;
        tok[n++] = p;
        while (*p && *p != ' ') p++;
        if (*p) *p++ = '\0';
    }
    if (n != 3) return -1;
    *in = tok[1];
    *out = tok[2];
    return 0;
}

/* Time `call` between two reads of timer 0 (exact modulo 2^32 ticks), the coarse counter
   read just outside them to unwrap; `ticks` (uint64_t) gets the total. */
#define TIMED(call, ticks)                                                    \
    do {                                                                      \
        uint32_t c0_ = mcu_coarse_now(), f0_ = mcu_timer_now(), f1_, c1_;     \
        call;                                                                 \
        f1_ = mcu_timer_now();                                                \
        c1_ = mcu_coarse_now();                                               \
        (ticks) = mcu_unwrap(mcu_ticks(f0_, f1_), c0_ - c1_);                 \
    } while (0)

/* instructions of `ticks` timer ticks, less the bracket: rounded to the nearest */
static uint32_t to_instructions(uint64_t ticks, uint32_t bracket, uint32_t calib_dt, uint32_t calib_dn)
{
    uint64_t n;
    if (ticks <= bracket) return 0;
    n = ((ticks - bracket) * calib_dn + calib_dt / 2u) / calib_dt;
    return n > 0xFFFFFFFFu ? 0xFFFFFFFFu : (uint32_t)n;
}

struct summary {
    uint32_t init_status, init_instructions, steps, workspace_bytes, heap_used, heap_size,
        stack_used, stack_size, bracket_ticks, calib_short_ticks, calib_long_ticks,
        calib_short_n, calib_long_n, real_size;
};

static void write_summary(const struct summary *s)
{
    out_put("BKCS", 4);
    out_u32(s->init_status);
    out_u32(s->init_instructions);
    out_u32(s->steps);
    out_u32(s->workspace_bytes);
    out_u32(s->heap_used);
    out_u32(s->heap_size);
    out_u32(s->stack_used);
    out_u32(s->stack_size);
    out_u32(s->bracket_ticks);
    out_u32(s->calib_short_ticks);
    out_u32(s->calib_long_ticks);
    out_u32(s->calib_short_n);
    out_u32(s->calib_long_n);
    out_u32(s->real_size);
    out_flush();
}

int main(void)
{
    static char line[1024];
    static unsigned char rec[IN_RECORD], hdr[16];
    char *in_path, *out_path;
    int in_handle, init_status;
    uint32_t count, k, calib_dt, calib_dn;
    uint64_t ticks;
    struct summary sum;
    LIB(settings) settings;
    LIB(result) res;
    real_t x[6], x_ref[6], thrust;

    memset(&sum, 0, sizeof sum);
    if (sh_cmdline(line, sizeof line) != 0 || parse_cmdline(line, &in_path, &out_path) != 0) {
        sh_write0("harness: usage: harness INPUT OUTPUT\n");
        return 2;
    }
    in_handle = sh_open(in_path, SH_MODE_RB);
    if (in_handle < 0 || sh_read(in_handle, hdr, sizeof hdr) != 0 || memcmp(hdr, "BKCI", 4) != 0
            || get_u32(hdr + 4) != FORMAT_VERSION || get_u32(hdr + 8) != sizeof(real_t)) {
        sh_write0("harness: INPUT is not a BKCI version 1 trace of this library's real type\n");
        return 2;
    }
    count = get_u32(hdr + 12);
    if (sh_flen(in_handle) != (long)(sizeof hdr + (uint64_t)count * IN_RECORD)) {
        sh_write0("harness: INPUT is shorter or longer than its header says\n");
        return 2;
    }
    out_handle = sh_open(out_path, SH_MODE_WB);
    if (out_handle < 0) {
        sh_write0("harness: cannot open OUTPUT\n");
        return 4;
    }

    mcu_timer_start();
    sum.bracket_ticks = mcu_bracket_ticks();
    sum.calib_short_ticks = mcu_calib_ticks(CALIB_SHORT);
    sum.calib_long_ticks = mcu_calib_ticks(CALIB_LONG);
    sum.calib_short_n = CALIB_SHORT;
    sum.calib_long_n = CALIB_LONG;
    calib_dt = sum.calib_long_ticks - sum.calib_short_ticks;   /* ticks of 2 (long - short) instructions */
    calib_dn = 2u * (CALIB_LONG - CALIB_SHORT);
    sum.real_size = (uint32_t)sizeof(real_t);
    sum.workspace_bytes = (uint32_t)sizeof ws;

    out_put("BKCO", 4);
    out_u32(FORMAT_VERSION);
    out_u32((uint32_t)sizeof(real_t));
    out_u32(count);

    LIB(default_settings)(&settings);
    TIMED(init_status = LIB(init)(&ws, &settings), ticks);
    sum.init_status = (uint32_t)init_status;
    sum.init_instructions = to_instructions(ticks, sum.bracket_ticks, calib_dt, calib_dn);
    if (init_status == 0) {
        for (k = 0; k < count; k++) {
            uint32_t flags;
            if (sh_read(in_handle, rec, IN_RECORD) != 0) break;
            memcpy(x, rec, sizeof x);
            memcpy(x_ref, rec + sizeof x, sizeof x_ref);
            memcpy(&thrust, rec + 12 * sizeof(real_t), sizeof thrust);
            flags = get_u32(rec + 13 * sizeof(real_t));
            if (flags & FLAG_NO_THRUST)
                TIMED(LIB(step)(&ws, x, x_ref, &res), ticks);
            else
                TIMED(LIB(step_thrust)(&ws, x, x_ref, thrust, &res), ticks);
            out_put(res.u, 3 * sizeof(real_t));
            out_u32((uint32_t)res.status);
            out_u32((uint32_t)res.controller);
            out_u32((uint32_t)res.iterations);
            out_u32(to_instructions(ticks, sum.bracket_ticks, calib_dt, calib_dn));
            out_u32((uint32_t)ticks);
            out_u32((uint32_t)(ticks >> 32));
            sum.steps++;
        }
    }
    sum.heap_used = mcu_heap_used();
    sum.heap_size = mcu_heap_size();
    sum.stack_used = mcu_stack_used();
    sum.stack_size = mcu_stack_size();
    write_summary(&sum);
    sh_close(in_handle);
    sh_close(out_handle);
    if (out_failed) return 4;
    if (init_status != 0) return 3;
    return sum.steps == count ? 0 : 2;
}
