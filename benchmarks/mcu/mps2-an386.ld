/* mps2-an386.ld -- QEMU mps2-an386 (Cortex-M4F), memory of hw/arm/mps2.c:
 *   0x00000000 4 MiB ZBT SSRAM1 (mirrored at 0x00400000): code and constants ("flash")
 *   0x20000000 4 MiB ZBT SSRAM2&3 (mirrored at 0x20400000): data, heap, stack
 *   0x01000000 16 KiB block RAM (mirrored to 0x0100ffff): not used
 *   0x21000000 16 MiB PSRAM: not used */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 4M
}
INCLUDE sections.ld
