/*
 * flexlink-m4.ld - the application image of the emulated flexlink-M4 board (emu_board.h; STM32G474-like:
 * 512 KiB flash at 0x08000000, 128 KiB SRAM at 0x20000000). firmware_model/cortex_m reads MEMORY.
 *
 * FLASH   the vector table (.isr_vector at 0x08000000), code, and every const table: the tanh, sine,
 *         CRC-32 and Stribeck tables (flexctl_tables.c), the AES T-table and S-box (flexlink_secoc.c),
 *         FLEXCTL_PARAMS_INIT and FLEXCTL_WEIGHTS_INIT (flexlink_app.c), then the .data initialisers.
 *         The tables stay in flash, as emu.ld and the cycle model (cortex_m/timing.py: zero wait states,
 *         2-cycle loads) assume: on an STM32G4 at 170 MHz that is flash behind the ART accelerator
 *         (PORTING.md: with 4 wait states a miss costs more; CCM SRAM is the place if a drive must bound it).
 * KEYPAGE the 2 KiB flash page holding the 16-byte SecOC key (written at commissioning, never linked).
 * NVM     the last 2 KiB flash page (the freshness trip counter, written through the flash controller).
 * RAM     .data, .bss, and the stack at the top (.stack, FLEXLINK_STACK_BYTES, _stack_bottom.._stack_top,
 *         painted with 0xA5A5A5A5 by Reset_Handler; word 0 of the vector table is _stack_top).
 */
MEMORY
{
    FLASH (rx)   : ORIGIN = 0x08000000, LENGTH = 0x7F000
    KEYPAGE (r)  : ORIGIN = 0x0807F000, LENGTH = 0x800
    NVM (r)      : ORIGIN = 0x0807F800, LENGTH = 0x800
    RAM (rwx)    : ORIGIN = 0x20000000, LENGTH = 0x20000
}

FLEXLINK_STACK_BYTES = 0x800;

ENTRY(Reset_Handler)

SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
    .text : { *(.text*) *(.rodata*) . = ALIGN(4); } > FLASH
    .data : { . = ALIGN(4); _sdata = .; *(.data*) . = ALIGN(4); _edata = .; } > RAM AT > FLASH
    _sidata = LOADADDR(.data);
    .bss (NOLOAD) : { . = ALIGN(4); _sbss = .; *(.bss*) *(COMMON) . = ALIGN(4); _ebss = .; } > RAM
    .stack (ORIGIN(RAM) + LENGTH(RAM) - FLEXLINK_STACK_BYTES) (NOLOAD) : {
        _stack_bottom = .;
        . = . + FLEXLINK_STACK_BYTES;
        _stack_top = .;
    } > RAM
    ASSERT(_ebss <= _stack_bottom, "flexlink-m4.ld: .data + .bss overlap the stack")
    /DISCARD/ : { *(.ARM.exidx*) *(.comment) }
}
