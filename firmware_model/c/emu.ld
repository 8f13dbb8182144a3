/*
 * emu.ld - the memory map of the emulator image (firmware_model/cortex_m reads MEMORY from here):
 * code and const data in flash, everything else in RAM. No startup code: the emulator loads
 * .data at its RAM address and the RAM starts zeroed. EXTERN keeps the entry points the
 * emulator calls (and the objects it reads) through --gc-sections.
 */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 0x80000
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 0x20000
}
ENTRY(emu_init)
EXTERN(emu_init emu_step emu_op emu_flip emu_read emu_halt flexctl_step emu_layout)
EXTERN(emu_ctl emu_measurement emu_command emu_status emu_weights emu_result)
EXTERN(emu_secoc_init emu_secoc_raw emu_secoc_frames emu_secoc_key emu_secoc_freshness)
EXTERN(flexlink_secoc_verify flexlink_secoc_mac)
SECTIONS
{
    .text : { *(.text*) *(.rodata*) } > FLASH
    .data : { *(.data*) } > RAM
    .bss (NOLOAD) : { *(.bss*) *(COMMON) } > RAM
    /DISCARD/ : { *(.ARM.exidx*) *(.comment) }
}
