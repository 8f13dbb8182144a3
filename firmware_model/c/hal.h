/*
 * hal.h - what the flexlink application (flexlink_app.c) needs of a board; a board layer implements it.
 *
 * Two board layers ship with the bundle, the application identical in both (PORTING.md):
 *   board/board_hil.c    HIL topology: the sensors arrive over CAN as the plant process sends them
 *                        (SensorFrame, SensorStrain, their SecOcAuth); the control step runs in the CAN
 *                        receive interrupt when the complete sample has arrived.
 *   board/board_drive.c  on-drive topology: hub encoder timer, strain ADC and current loop on the board;
 *                        the step runs in a periodic control-timer interrupt; CAN carries host frames only.
 * board/board_host.c is the host-test board (the application built with gcc, driven from Python).
 *
 * Units are raw: microseconds, CAN ids (bit 31: extended id), bytes, encoder counts, signed ADC counts,
 * Q15 torque fraction. Every function is called from interrupt context except hal_init and
 * hal_wait_for_interrupt; the application is not re-entrant, so a board raises its interrupts at one
 * priority (or masks one while the other runs).
 */
#ifndef HAL_H
#define HAL_H

#include <stdint.h>

#include "flexlink_nvm.h"

#define HAL_CAN_ID_EXTENDED 0x80000000u /* bit 31 of a CAN id: a 29-bit (extended) id */
#define HAL_CAN_MAX_DLC 8u

/* Clocks, CAN, the microsecond timebase, and (on-drive) the encoder timer, ADC, current loop and the
 * periodic control timer: configured, their interrupts still off (the application is not initialised). */
void hal_init(void);

/* Enable the board's interrupts (CAN receive; on-drive also the control timer), after flexlink_app_init. */
void hal_start(void);

/* Free-running microsecond counter (wraps at 2^32; the application takes differences). */
uint32_t hal_now_us(void);

/* Pop the head frame of the receive FIFO into id (bit 31: extended), *dlc (0..8) and data[0..dlc-1];
 * nonzero if one was pending. */
int hal_can_receive(uint32_t *id, uint8_t *dlc, uint8_t data[HAL_CAN_MAX_DLC]);

/* Send one 8-byte frame with a standard id; nonzero on success, zero when no mailbox is free (the frame
 * is dropped; the application counts it). */
int hal_can_send(uint32_t id, const uint8_t data[HAL_CAN_MAX_DLC]);

/* The torque command (Q15 fraction of the torque limit) for the current loop (HIL board: nothing, the
 * TorqueCommand frame is the command). */
void hal_set_torque_q15(int16_t torque_q15);

/* The deployment's 16-byte SecOC key (flexlink keygen), provisioned separately from the firmware image
 * (a flash page written at commissioning); called once at start-up. Returns nonzero when a key is
 * provisioned, zero when the page is blank (all 0xFF): the application then refuses to arm. Never
 * compiled into the bundle, so every export is byte-identical and one image fits every arm. */
int hal_secoc_key(uint8_t key[16]);

/* The flash driver of the board's NVM page that keeps the trip counter (flexlink_nvm.h; the emulated board:
 * flexlink_nvm_emu_driver()), or NULL when the board keeps none (trip 0: the freshness of protocol version 4). */
const flexlink_nvm_driver_t *hal_nvm_driver(void);

/* Sleep until the next interrupt (WFI). */
void hal_wait_for_interrupt(void);

#endif /* HAL_H */
