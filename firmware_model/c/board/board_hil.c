/*
 * board_hil.c - the HIL topology on the emulated flexlink-M4 board: the sensors arrive over EMUCAN as
 * the plant process sends them (SensorFrame, SensorStrain, their SecOcAuth), and the control step runs
 * in CAN_RX_IRQHandler when the complete sample has arrived (inside flexlink_app_on_frame: the
 * TorqueCommand leaves before the sample's SecOcAuth is read). The periodic work (telemetry, sensor
 * timeout, heartbeat) follows when the FIFO is drained and no authenticator of the answered sample is
 * still due, as the Python node's I/O loop defers it; CONTROL_TIMER_IRQHandler is the idle tick that
 * runs it when no frame comes (a stalled plant: the sensor timeout), the role of the Python loop's
 * 2 ms receive timeout. No encoder, ADC or current loop: the TorqueCommand frame is the command.
 */
#include <stdint.h>

#include "board_emu.h"
#include "flexlink_app.h"
#include "hal.h"

void CAN_RX_IRQHandler(void);
void CONTROL_TIMER_IRQHandler(void);

void hal_init(void)
{
    /* the emulated EMUCAN and TIMEBASE need no configuration (a real board: clocks, CAN bit timing and
     * acceptance filters for the ids of flexlink_app.h, a 1 MHz timebase, the idle tick) */
}

void hal_start(void)
{
    /* a real board: enable the CAN RX and idle-tick interrupts in the NVIC */
}

void hal_set_torque_q15(int16_t torque_q15)
{
    (void)torque_q15; /* the plant applies the TorqueCommand */
}

void CAN_RX_IRQHandler(void)
{
    uint32_t now_us = hal_now_us();
    hal_emu_receive_all(now_us);
    if (flexlink_app_poll_due() != 0) {
        flexlink_app_poll(now_us);
    }
}

void CONTROL_TIMER_IRQHandler(void)
{
    flexlink_app_poll(hal_now_us());
}
