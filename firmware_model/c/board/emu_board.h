/*
 * emu_board.h - the emulated flexlink-M4 board: the register map shared by the C image
 * (board_hil.c, board_drive.c, startup_m4.c) and its runner (unicorn, --controller pil).
 *
 * Verbatim from /work/EMU_BOARD.md (the contract between the image and the runner). A change
 * is made here AND in that text, by whoever needs it, and announced by committing this file.
 *
 * Target: Cortex-M4F class (STM32G474-like: 170 MHz, FLASH 0x08000000 512 KiB, SRAM 0x20000000
 * 128 KiB), Thumb-2, no FPU use. Vector table in section .isr_vector at 0x08000000 (word 0
 * initial SP = top of RAM, word 1 Reset_Handler, then the standard Cortex-M exceptions, then
 * the IRQs: vector slot = 16 + irq). Reset_Handler copies .data, zeroes .bss, paints the stack
 * region [_stack_bottom, _stack_top) with EMU_STACK_PAINT, calls main(); main() runs board init,
 * app init, then forever hal_wait_for_interrupt() (a wfi).
 *
 * The runner does no NVIC emulation: it boots from Reset_Handler until the PC reaches the wfi
 * inside hal_wait_for_interrupt, and raises an interrupt by calling the handler in the vector
 * slot (LR = a sentinel return address, SP = the current MSP) until it returns to the sentinel.
 *
 * All registers are 32 bits, little endian.
 */
#ifndef EMU_BOARD_H
#define EMU_BOARD_H

/* ---- memory ---- */
#define EMU_FLASH_BASE 0x08000000u
#define EMU_FLASH_SIZE 0x00080000u /* 512 KiB */
#define EMU_RAM_BASE 0x20000000u
#define EMU_RAM_SIZE 0x00020000u /* 128 KiB */
#define EMU_CLOCK_HZ 170000000u
#define EMU_STACK_PAINT 0xA5A5A5A5u
/* fwapp additions: board/flexlink-m4.ld's MEMORY splits the flash into FLASH 0x08000000 (0x7F000),
 * KEYPAGE 0x0807F000 (0x800) and NVM 0x0807F800 (0x800), non-overlapping: map every region it names.
 * Symbols a runner may use: _stack_bottom, _stack_top (the painted stack, 2 KiB at the top of RAM),
 * flexlink_app_config (RAM, .data: {uint32_t sensor_timeout_us}; write 2000000 after boot for a lock-step
 * run, as LOCKSTEP_SENSOR_TIMEOUT_S), flexlink_app_stats (flexlink_app.h: the node's counters).
 * Load the ELF by its program headers (PT_LOAD at p_paddr, as a flash programmer does): .data's initial
 * values live in flash after .text (LMA) and Reset_Handler copies them to RAM; writing sections at their
 * run addresses (what cortex_m.emulator.CortexM does) leaves them out of flash and .data boots as zeros. */

/* ---- interrupts (vector slot = EMU_IRQ_VECTOR_BASE + irq) ---- */
#define EMU_IRQ_VECTOR_BASE 16u
#define EMU_IRQ_CAN_RX 0u        /* CAN_RX_IRQHandler: the runner has put >= 1 frame into the RX FIFO */
#define EMU_IRQ_CONTROL_TIMER 1u /* CONTROL_TIMER_IRQHandler: the on-drive board's 8 ms control timer */
/* fwapp addition (image side, nothing changes for the drive board): on the HIL board irq 1 is the idle tick
 * that runs the periodic work (telemetry, sensor timeout, heartbeat) when no frame comes -- the role of the
 * Python I/O loop's 2 ms receive timeout. The HIL board also runs that work at the end of CAN_RX_IRQHandler
 * once the FIFO is drained and the answered sample's SecOcAuth has been read; a runner that never raises
 * irq 1 gets no sensor timeout from a silent plant. Raise it e.g. every 2 ms of runner time. */
#define EMU_VECTOR_SYSTICK 15u   /* SysTick: unused */
#define EMU_CONTROL_PERIOD_US 8000u

/* ---- EMUCAN (classic CAN 2.0, 11/29-bit ids, DLC 0..8) ---- */
#define EMU_CAN_BASE 0x40006400u
#define EMU_CAN_RX_COUNT 0x00u   /* R: frames in the RX FIFO (depth 32; overflow drops newest, counted in RX_OVERRUN) */
#define EMU_CAN_RX_ID 0x04u      /* R: id of the head frame; bit 31 = extended id */
#define EMU_CAN_RX_DLC 0x08u     /* R: DLC of the head frame */
#define EMU_CAN_RX_DATA0 0x0Cu   /* R: bytes 0..3 of the head frame (byte 0 = bits 7..0) */
#define EMU_CAN_RX_DATA1 0x10u   /* R: bytes 4..7 */
#define EMU_CAN_RX_POP 0x14u     /* W: write 1: drop the head frame */
#define EMU_CAN_RX_OVERRUN 0x18u /* R: frames lost to a full FIFO since reset */
#define EMU_CAN_TX_ID 0x20u      /* W: id (bit 31 = extended) */
#define EMU_CAN_TX_DLC 0x24u     /* W: DLC */
#define EMU_CAN_TX_DATA0 0x28u   /* W: bytes 0..3 */
#define EMU_CAN_TX_DATA1 0x2Cu   /* W: bytes 4..7 */
#define EMU_CAN_TX_SEND 0x30u    /* W: write 1: the frame in TX_* is sent (the runner puts it on the bus at once) */
#define EMU_CAN_TX_FREE 0x34u    /* R: free TX mailboxes (the runner reports 3; 0: a send is dropped, counted by the app) */
#define EMU_CAN_RX_FIFO_DEPTH 32u
#define EMU_CAN_ID_EXTENDED 0x80000000u

/* ---- TIMEBASE (a free-running microsecond counter, TIM2-like) ---- */
#define EMU_TIMEBASE_BASE 0x40000000u
#define EMU_TIMEBASE_NOW_US 0x00u /* R: 32-bit microseconds since reset (lock-step: simulated time) */

/* ---- NVM (last 2 KiB flash page, memory-mapped read; write through the controller) ---- */
#define EMU_NVM_PAGE 0x0807F800u
#define EMU_NVM_PAGE_SIZE 0x00000800u /* 2 KiB */
#define EMU_NVM_CTRL_BASE 0x40022000u
#define EMU_NVM_UNLOCK 0x00u  /* W: write EMU_NVM_KEY1 then EMU_NVM_KEY2 */
#define EMU_NVM_ERASE 0x04u   /* W: write 1: erase the page to 0xFF (the runner counts erases: wear) */
#define EMU_NVM_ADDR 0x08u    /* W: target address inside the page (8-byte aligned) */
#define EMU_NVM_DATA_LO 0x0Cu /* W: low word of a double-word */
#define EMU_NVM_DATA_HI 0x10u /* W: high word; writing it programs the double-word (only 0xFF.. -> value) */
#define EMU_NVM_KEY1 0x45670123u
#define EMU_NVM_KEY2 0xCDEF89ABu

/* ---- on-drive board only: ENCODER and ADC ---- */
#define EMU_ENCODER_BASE 0x40012C00u
#define EMU_ENCODER_CNT 0x00u /* R: 32-bit signed accumulated hub encoder count */
#define EMU_ADC_BASE 0x50000000u
#define EMU_ADC_DATA0 0x00u       /* R: DATA[0..3] at +0x00,+0x04,+0x08,+0x0C: signed 16-bit strain ADC (sign-extended) */
#define EMU_ADC_DATA_STRIDE 0x04u
#define EMU_ADC_CHANNELS 4u
#define EMU_ADC_READY 0x10u       /* R: 1 when this period's conversion completed (fresh), 0 when stale */
#define EMU_ADC_TORQUE_Q15 0x20u  /* W: the current loop's torque setpoint (signed Q15 of the torque limit) */

/* ---- fwapp addition: the CRC unit of the CRC-unit build (firmware_model/cortex_m/crc_unit.py) ---- */
/* STM32 layout, zlib-compatible configuration: DR (+0x00) takes a word and reads the reflected CRC register,
 * CR (+0x08) bit 0 RESET loads INIT (+0x10). Used only by images built with
 * EXTRA_CFLAGS=-DFLEXCTL_HAL_CRC32_EXTERNAL (the runner then maps cortex_m.crc_unit.CrcUnit there). */
#define EMU_CRC_BASE 0x40023000u
#define EMU_CRC_REG_DR 0x00u
#define EMU_CRC_REG_CR 0x08u
#define EMU_CRC_REG_INIT 0x10u

/* ---- key provisioning ---- */
#define EMU_KEY_PAGE 0x0807F000u /* the 16-byte SecOC key (written by the runner before boot) */
#define EMU_KEY_SIZE 16u         /* all 0xFF = unprovisioned: the app refuses to arm and says so */

#endif /* EMU_BOARD_H */
