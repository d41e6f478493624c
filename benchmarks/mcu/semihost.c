/* semihost.c -- the semihosting calls the harness needs (see semihost.h). */
#include "semihost.h"

#include <string.h>

enum {
    SYS_OPEN = 0x01,
    SYS_CLOSE = 0x02,
    SYS_WRITE0 = 0x04,
    SYS_WRITE = 0x05,
    SYS_READ = 0x06,
    SYS_FLEN = 0x0C,
    SYS_GET_CMDLINE = 0x15,
    SYS_EXIT = 0x18,
    SYS_EXIT_EXTENDED = 0x20
};
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u

/* r0 = operation, r1 = pointer to the argument block; the result comes back in r0 */
static int sh_call(int op, const void *args)
{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = args;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

int sh_open(const char *path, int mode)
{
    uint32_t args[3];
    args[0] = (uint32_t)(uintptr_t)path;
    args[1] = (uint32_t)mode;
    args[2] = (uint32_t)strlen(path);
    return sh_call(SYS_OPEN, args);
}

int sh_close(int handle)
{
    uint32_t args[1];
    args[0] = (uint32_t)handle;
    return sh_call(SYS_CLOSE, args);
}

long sh_flen(int handle)
{
    uint32_t args[1];
    args[0] = (uint32_t)handle;
    return sh_call(SYS_FLEN, args);
}

int sh_read(int handle, void *buf, size_t n)
{
    uint32_t args[3];
    args[0] = (uint32_t)handle;
    args[1] = (uint32_t)(uintptr_t)buf;
    args[2] = (uint32_t)n;
    return sh_call(SYS_READ, args);
}

int sh_write(int handle, const void *buf, size_t n)
{
    uint32_t args[3];
    args[0] = (uint32_t)handle;
    args[1] = (uint32_t)(uintptr_t)buf;
    args[2] = (uint32_t)n;
    return sh_call(SYS_WRITE, args);
}

void sh_write0(const char *text) { (void)sh_call(SYS_WRITE0, text); }

int sh_cmdline(char *buf, size_t n)
{
    uint32_t args[2];
    args[0] = (uint32_t)(uintptr_t)buf;
    args[1] = (uint32_t)n;
    return sh_call(SYS_GET_CMDLINE, args);
}

void sh_exit(int status)
{
    /* SYS_EXIT_EXTENDED carries an exit code on AArch32 (QEMU: the process exits with it);
       plain SYS_EXIT would only tell success (0) from failure (1). */
    uint32_t args[2];
    args[0] = ADP_STOPPED_APPLICATION_EXIT;
    args[1] = (uint32_t)status;
    (void)sh_call(SYS_EXIT_EXTENDED, args);
    (void)sh_call(SYS_EXIT, (const void *)(uintptr_t)(status == 0 ? ADP_STOPPED_APPLICATION_EXIT : 0u));
    for (;;) {
    }
}
