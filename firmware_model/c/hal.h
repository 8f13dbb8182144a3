/*
 * hal.h - the hardware the example main loop needs; the drive's board support implements it.
 *
 * Every function is called from the control interrupt except hal_init / hal_wait_for_interrupt.
 * Units are raw: encoder counts, signed ADC counts, Q15 torque fraction.
 */
#ifndef HAL_H
#define HAL_H

#include <stdint.h>

/* Clocks, encoder timer, ADC, CAN, and a periodic timer interrupt every period_us that calls
 * flexlink_control_isr() (the vector table entry of that timer). */
void hal_init(uint32_t period_us);

/* Latest hub encoder position (accumulated, signed) and strain ADC readings (gauges of them). */
int32_t hal_encoder_counts(void);
void hal_strain_adc(int16_t *adc, uint32_t gauges);

/* Nonzero while the most recent sensor sample is fresh (e.g. the ADC conversion of this
 * period completed); zero when the sensor timeout expired. */
int hal_sensor_fresh(void);

/* Write the torque command (Q15 fraction of the torque limit) to the current loop. */
void hal_set_torque_q15(int16_t torque_q15);

/* Pop one pending host frame (CAN id and 8 data bytes) into the arguments; nonzero if one was
 * pending. Send one frame; nonzero on success (frames are dropped when the mailbox is full). */
int hal_can_receive(uint32_t *id, uint8_t data[8]);
int hal_can_send(uint32_t id, const uint8_t data[8]);

/* The deployment's 16-byte SecOC key (flexlink keygen), provisioned separately from the firmware image
 * (e.g. a flash page written at commissioning, readable only by this code); called once at start-up.
 * Never compiled into the bundle, so every export is byte-identical and one image fits every arm. */
void hal_secoc_key(uint8_t key[16]);

/* Sleep until the next interrupt (WFI). */
void hal_wait_for_interrupt(void);

/* Implemented by the application: the periodic timer interrupt handler. */
void flexlink_control_isr(void);

#endif /* HAL_H */
