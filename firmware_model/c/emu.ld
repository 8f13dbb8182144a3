/*
 * emu.ld - the memory map of the emulator image (firmware_model/cortex_m reads MEMORY from here):
 * code and const data in flash, everything else in RAM. No startup code: the emulator loads
 * .data at its RAM address and the RAM starts zeroed. EXTERN keeps the entry points the
 * emulator calls (and the objects it reads) through --gc-sections, and flexctl_rshift_round_var (its M4
 * assembly path against fixed.py, tests/firmware_model/test_cortex_m_controller.py).
 */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 0x80000
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 0x20000
}
ENTRY(flexctl_emu_init)
EXTERN(flexctl_emu_init flexctl_emu_step flexctl_emu_op flexctl_emu_flip flexctl_emu_read flexctl_emu_halt flexctl_step flexctl_emu_layout)
EXTERN(flexctl_emu_ctl flexctl_emu_measurement flexctl_emu_command flexctl_emu_status flexctl_emu_weights flexctl_emu_result)
EXTERN(flexctl_emu_secoc_init flexctl_emu_secoc_raw flexctl_emu_secoc_frames flexctl_emu_secoc_key flexctl_emu_secoc_freshness)
EXTERN(flexlink_secoc_verify flexlink_secoc_mac)
EXTERN(flexctl_rshift_round_var)
SECTIONS
{
    .text : { *(.text*) *(.rodata*) } > FLASH
    .data : { *(.data*) } > RAM
    .bss (NOLOAD) : { *(.bss*) *(COMMON) } > RAM
    /DISCARD/ : { *(.ARM.exidx*) *(.comment) }
}
