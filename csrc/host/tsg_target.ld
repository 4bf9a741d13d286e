/*
 * Memory map of the emulated Cortex-M4F benchmark image (tsgyro-rt target
 * timing; host/test code, not firmware): code and constants in flash at
 * 0x08000000 (STM32F4-style), data, bss and the stack in SRAM at 0x20000000.
 * There is no startup code: the emulator loads .data at its run address and
 * zero-fills .bss, sets SP = __stack_top and calls tsg_target_run().
 */
ENTRY(tsg_target_run)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
}

SECTIONS
{
    .text : { *(.text .text.*) . = ALIGN(8); } > FLASH
    .rodata : { *(.rodata .rodata.*) . = ALIGN(8); } > FLASH
    .ARM.exidx : { *(.ARM.exidx .ARM.exidx.* .gnu.linkonce.armexidx.*) } > FLASH
    .data : { *(.data .data.*) . = ALIGN(8); } > RAM AT > FLASH
    .bss (NOLOAD) : { *(.bss .bss.* COMMON) . = ALIGN(8); __bss_end = .; } > RAM
    __stack_top = ORIGIN(RAM) + LENGTH(RAM);
}
