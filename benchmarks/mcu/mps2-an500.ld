/* mps2-an500.ld -- QEMU mps2-an500 (Cortex-M7), memory of hw/arm/mps2.c:
 *   0x00000000 4 MiB ZBT SSRAM1 (mirrored at 0x00400000): code and constants ("flash")
 *   0x20000000 4 MiB ZBT SSRAM2&3 (mirrored at 0x20400000): data, heap, stack
 *   0x60000000 16 MiB PSRAM: not used
 * No block RAM on this image (AN385/AN386 have 16 KiB at 0x01000000). */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 4M
}
INCLUDE sections.ld
