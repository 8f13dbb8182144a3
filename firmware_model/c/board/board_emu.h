/*
 * board_emu.h - register access and the CAN, timebase and key-page part of hal.h on the emulated
 * flexlink-M4 board (emu_board.h), shared by board_hil.c and board_drive.c.
 */
#ifndef BOARD_EMU_H
#define BOARD_EMU_H

#include <stdint.h>

#include "emu_board.h"

#define EMU_REG(base, offset) (*(volatile uint32_t *)((uintptr_t)(base) + (uintptr_t)(offset)))

/* CAN_RX_IRQHandler's body for host and sensor frames: every frame in the RX FIFO to the application. */
void hal_emu_receive_all(uint32_t now_us);

#endif /* BOARD_EMU_H */
