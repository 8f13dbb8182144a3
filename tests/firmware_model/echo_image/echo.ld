/* The runner's test image (tests/firmware_model/test_image_runner.py): the board's memory map. */
MEMORY
{
  FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 0x00080000
  RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 0x00020000
}
ENTRY(Reset_Handler)
_stack_size = 0x400;
SECTIONS
{
  .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
  .text : { *(.text*) *(.rodata*) . = ALIGN(4); _etext = .; } > FLASH
  .data : AT(_etext) { _sdata = .; *(.data*) . = ALIGN(4); _edata = .; } > RAM
  .bss : { _sbss = .; *(.bss*) *(COMMON) . = ALIGN(4); _ebss = .; } > RAM
_stack_top = ORIGIN(RAM) + LENGTH(RAM);
_stack_bottom = _stack_top - _stack_size;
}
