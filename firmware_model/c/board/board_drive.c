/*
 * board_drive.c - the on-drive topology on the emulated flexlink-M4 board: the hub encoder is a timer's
 * counter (ENCODER CNT), the strain gauges an ADC (DATA[0..3], READY: this period's conversion
 * completed), the torque goes to the current loop (TORQUE_Q15); CONTROL_TIMER_IRQHandler runs one
 * control period every 8 ms: host frames received since the last period, the sample, the step, the
 * TorqueCommand (status for the host), the periodic work. CAN carries host frames only; a host frame
 * arriving between periods is taken at once by CAN_RX_IRQHandler (one interrupt priority for both).
 */
#include <stdint.h>

#include "board_emu.h"
#include "flexlink_app.h"
#include "hal.h"

void CAN_RX_IRQHandler(void);
void CONTROL_TIMER_IRQHandler(void);

void hal_init(void)
{
    /* the emulated peripherals need no configuration (a real board: encoder mode of a timer, ADC
     * triggered by the control timer, the current loop, the control timer at FLEXCTL_PARAMS_PERIOD_US) */
}

void hal_start(void)
{
    /* a real board: enable the CAN RX and control-timer interrupts in the NVIC, start the timer */
}

void hal_set_torque_q15(int16_t torque_q15)
{
    EMU_REG(EMU_ADC_BASE, EMU_ADC_TORQUE_Q15) = (uint32_t)(int32_t)torque_q15;
}

void CAN_RX_IRQHandler(void)
{
    hal_emu_receive_all(hal_now_us());
}

void CONTROL_TIMER_IRQHandler(void)
{
    uint32_t now_us = hal_now_us();
    int16_t strain_adc[EMU_ADC_CHANNELS];
    uint32_t i;
    hal_emu_receive_all(now_us);
    for (i = 0u; i < EMU_ADC_CHANNELS; ++i) {
        strain_adc[i] = (int16_t)EMU_REG(EMU_ADC_BASE, EMU_ADC_DATA0 + (EMU_ADC_DATA_STRIDE * i));
    }
    flexlink_app_on_local_sample((int32_t)EMU_REG(EMU_ENCODER_BASE, EMU_ENCODER_CNT), strain_adc,
                                 (EMU_REG(EMU_ADC_BASE, EMU_ADC_READY) != 0u) ? 1 : 0, now_us);
    flexlink_app_poll(now_us);
}
