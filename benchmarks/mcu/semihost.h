/* semihost.h -- ARM semihosting (BKPT 0xAB on M-profile): the host's files and exit code.
 *
 * Operation numbers and argument blocks of the Arm semihosting specification v2
 * ("Semihosting for AArch32 and AArch64"); QEMU serves them with
 * `-semihosting-config enable=on,target=native`.
 */
#ifndef MCU_SEMIHOST_H
#define MCU_SEMIHOST_H

#include <stddef.h>
#include <stdint.h>

#define SH_MODE_RB 1   /* fopen "rb" */
#define SH_MODE_WB 5   /* fopen "wb" */

int sh_open(const char *path, int mode);                  /* handle, or -1 */
int sh_close(int handle);
long sh_flen(int handle);                                 /* length in bytes, or -1 */
int sh_read(int handle, void *buf, size_t n);             /* bytes NOT read (0: all) */
int sh_write(int handle, const void *buf, size_t n);      /* bytes NOT written (0: all) */
void sh_write0(const char *text);                         /* text to the host's stderr/console */
int sh_cmdline(char *buf, size_t n);                      /* the command line; 0 on success */
void sh_exit(int status) __attribute__((noreturn));       /* the host process exits with status */

#endif /* MCU_SEMIHOST_H */
