/* sections.ld -- output sections of the harness, INCLUDEd by the board scripts after their
 * MEMORY: code and constants in FLASH (QEMU loads the ELF there), .data copied to RAM by
 * reset_handler, .bss zeroed, the heap from the end of .bss to the stack, the stack
 * (STACK_SIZE, default 64 KiB) at the top of RAM, or at RAM_LIMIT bytes above its origin when
 * that is given (--defsym RAM_LIMIT=...: the RAM of a smaller part, as one contiguous block). */
ENTRY(reset_handler)
STACK_SIZE = DEFINED(STACK_SIZE) ? STACK_SIZE : 0x10000;

SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
    .text : { *(.text .text.*) *(.glue_7 .glue_7t .vfp11_veneer .v4_bx) } > FLASH
    .rodata : { *(.rodata .rodata.*) } > FLASH
    .ARM.exidx : { *(.ARM.exidx .ARM.exidx.* .gnu.linkonce.armexidx.*) } > FLASH
    .data : ALIGN(8)
    {
        __data_start = .;
        *(.data .data.*)
        . = ALIGN(8);
        __data_end = .;
    } > RAM AT > FLASH
    __data_load = LOADADDR(.data);
    .bss (NOLOAD) : ALIGN(8)
    {
        __bss_start = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(8);
        __bss_end = .;
    } > RAM
    __flash_start = ORIGIN(FLASH);
    __flash_size = LENGTH(FLASH);
    __heap_start = __bss_end;
    __stack_top = ORIGIN(RAM) + (DEFINED(RAM_LIMIT) ? RAM_LIMIT : LENGTH(RAM));
    ASSERT(__stack_top <= ORIGIN(RAM) + LENGTH(RAM), "RAM_LIMIT exceeds the board's RAM")
    __stack_bottom = __stack_top - STACK_SIZE;
    __heap_end = __stack_bottom;
    ASSERT(__bss_end <= __stack_bottom, "RAM overflow: .data + .bss + STACK_SIZE exceed the RAM (the board's, or RAM_LIMIT)")
    /DISCARD/ : { *(.init .fini .init_array* .fini_array* .preinit_array* .ctors .dtors) }
}
