/*
 * example_main.c - a Cortex-M main loop around the controller (documentation and a build
 * check; adapt the HAL to the drive).
 *
 * The timer interrupt at the sample period T runs one complete control step: read the
 * sensors, apply host mode commands received over CAN (flexlink.dbc ModeCommand, decoded
 * with the generated flexlink_can.h), flexctl_step, write the torque, send the torque frame.
 * Everything is static; the step never allocates and uses no floating point.
 */
#include <stdint.h>

#include "flexctl.h"
#include "flexctl_params.h"
#include "flexlink_can.h"
#include "flexlink_e2e.h"
#include "flexlink_secoc.h"
#include "hal.h"

#ifndef FLEXLINK_NODE_ID
#define FLEXLINK_NODE_ID 0u /* the arm's node id 0..7: every flexlink id is the DBC id + it */
#endif
#define MODE_COMMAND_ID ((uint32_t)FLEXLINK_CAN_MODE_COMMAND_FRAME_ID + FLEXLINK_NODE_ID)
#define TORQUE_COMMAND_ID ((uint32_t)FLEXLINK_CAN_TORQUE_COMMAND_FRAME_ID + FLEXLINK_NODE_ID)

static const flexctl_params_t params = FLEXCTL_PARAMS_INIT;      /* flash */
static const flexctl_weights_t initial_weights = FLEXCTL_WEIGHTS_INIT; /* flash */
static flexctl_t ctl;                                             /* RAM */
static uint16_t sample_counter;
#define SECOC_AUTH_ID ((uint32_t)FLEXLINK_CAN_SEC_OC_AUTH_FRAME_ID + FLEXLINK_NODE_ID)
static flexlink_secoc_key_t secoc_key;                 /* RAM, expanded from hal_secoc_key() at start-up */

/* Host mode commands (ModeCommand.command values of flexlink.dbc). */
static void apply_mode_command(uint8_t command)
{
    switch (command) {
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_ENABLE_CHOICE: flexctl_enable(&ctl); break;
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_DISABLE_CHOICE: flexctl_disable(&ctl); break;
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_LEARNING_ON_CHOICE: flexctl_set_learning(&ctl, 1); break;
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_LEARNING_OFF_CHOICE: flexctl_set_learning(&ctl, 0); break;
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_RESET_CHOICE: flexctl_reset(&ctl); break;
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_RESET_WEIGHTS_CHOICE:
        (void)flexctl_restore_weights(&ctl, &initial_weights);
        break;
    default: break;
    }
}

/* A ModeCommand waits for the SecOcAuth after it; only an authenticated one is carried out (a single
 * pending frame here; hil/nodes/controller_node.py keeps the last four, so a forged frame slipped in
 * between cannot make the genuine one fail). */
static void receive_host_frames(void)
{
    /* sequence 0: CRC only, the SecOC freshness value orders these streams */
    static flexlink_e2e_checker_t mode_checker = {.data_id = (uint16_t)MODE_COMMAND_ID, .max_delta = 3u, .sequence = 0u};
    static flexlink_e2e_checker_t auth_checker = {.data_id = (uint16_t)SECOC_AUTH_ID, .max_delta = 3u, .sequence = 0u};
    static flexlink_secoc_freshness_t mode_freshness; /* the last authenticated ModeCommand FV */
    static uint8_t pending_mode[8];                   /* the last ModeCommand, waiting for its SecOcAuth */
    static uint8_t mode_pending;
    uint32_t id;
    uint8_t data[8];
    while (hal_can_receive(&id, data) != 0) {
        if (id == MODE_COMMAND_ID) {
            uint32_t i;
            if (flexlink_e2e_check(&mode_checker, data, (uint32_t)sizeof data) != FLEXLINK_E2E_OK) {
                continue; /* wrong length or bad CRC: never acted on */
            }
            for (i = 0u; i < 8u; ++i) {
                pending_mode[i] = data[i];
            }
            mode_pending = 1u;
        } else if ((id == SECOC_AUTH_ID) && (mode_pending != 0u)) {
            struct flexlink_can_sec_oc_auth_t auth;
            struct flexlink_can_mode_command_t mode;
            if ((flexlink_e2e_check(&auth_checker, data, (uint32_t)sizeof data) != FLEXLINK_E2E_OK)
                || (flexlink_can_sec_oc_auth_unpack(&auth, data, sizeof data) != 0)
                || (auth.secured_message != FLEXLINK_CAN_SEC_OC_AUTH_SECURED_MESSAGE_MODE_COMMAND_CHOICE)) {
                continue;
            }
            if ((flexlink_secoc_verify(&secoc_key, &mode_freshness, (uint16_t)MODE_COMMAND_ID, pending_mode, 1u,
                                       auth.freshness, auth.mac) != 0)
                && (flexlink_can_mode_command_unpack(&mode, pending_mode, sizeof pending_mode) == 0)) {
                mode_pending = 0u;
                apply_mode_command(mode.command);
            }
        } else {
            /* another node's frame or a SecOcAuth without a pending ModeCommand: ignored */
        }
    }
}

static void send_torque_frame(const flexctl_command_t *cmd)
{
    static uint8_t tx_counter;
    struct flexlink_can_torque_command_t frame;
    flexctl_status_t status;
    uint8_t data[8];
    flexctl_get_status(&ctl, &status);
    frame.crc = 0u; /* filled in by flexlink_e2e_protect after packing */
    frame.counter = tx_counter;
    frame.controller_state = cmd->state;
    frame.torque_q15 = cmd->torque_q15;
    frame.sample_counter = sample_counter;
    frame.fault_code = status.fault_code;
    frame.learning_enabled = status.learning_enabled;
    frame.torque_saturated = 0u;
    /* Protocol version 4 (docs/safety.md): the stop the drive executes on its own encoder when the
       controller is not in RUN -- SS2, brake to standstill and hold -- instead of a coast at zero torque. */
    frame.stop_request = (cmd->state == (uint8_t)FLEXCTL_STATE_RUN) ? FLEXLINK_CAN_TORQUE_COMMAND_STOP_REQUEST_NONE_CHOICE
                                                                    : FLEXLINK_CAN_TORQUE_COMMAND_STOP_REQUEST_SS2_CHOICE;
    if (flexlink_can_torque_command_pack(data, &frame, sizeof data) == 8) {
        flexlink_e2e_protect((uint16_t)TORQUE_COMMAND_ID, data, tx_counter);
        (void)hal_can_send(TORQUE_COMMAND_ID, data);
    }
    tx_counter = (uint8_t)((tx_counter + 1u) & 0x0Fu);
}

/* The periodic timer interrupt: one control period. */
void flexlink_control_isr(void)
{
    flexctl_measurement_t m;
    flexctl_command_t cmd;
    uint32_t i;
    uint32_t zero_clamps = 0u; /* 1 when the calibration's zero took the counts beyond int32 (clamped) */

    receive_host_frames();
    if (hal_sensor_fresh() == 0) {
        flexctl_sensor_timeout(&ctl); /* latches FAULT; this step commands zero torque */
    }
    /* counted from the calibration's encoder zero (flexlink deploy calibrate, [calibration] encoder_zero_counts) */
    m.encoder_counts = flexctl_sat32((int64_t)hal_encoder_counts() - (int64_t)FLEXCTL_PARAMS_ENCODER_ZERO_COUNTS, &zero_clamps);
    m.setpoint_counts = 0; /* from the Setpoint frame (FLEXLINK_CAN_SETPOINT_FRAME_ID) in a real drive */
    m.tip_truth_counts = 0;
    for (i = 0u; i < FLEXCTL_MAX_GAUGES; ++i) {
        m.strain_adc[i] = 0;
    }
    hal_strain_adc(m.strain_adc, params.gauge_count);
    flexctl_step(&ctl, &m, &cmd);
    hal_set_torque_q15(cmd.torque_q15);
    send_torque_frame(&cmd);
    sample_counter = (uint16_t)(sample_counter + 1u);
}

int main(void)
{
    if (flexctl_init(&ctl, &params, &initial_weights) != FLEXCTL_OK) {
        for (;;) {
            hal_wait_for_interrupt(); /* configuration does not fit this build: never run */
        }
    }
    {
        uint8_t raw[FLEXLINK_SECOC_KEY_BYTES];
        volatile uint8_t *const wipe = raw; /* volatile: the compiler must not drop the dead stores */
        uint32_t i;
        hal_secoc_key(raw);
        flexlink_secoc_init(&secoc_key, raw);
        for (i = 0u; i < FLEXLINK_SECOC_KEY_BYTES; ++i) {
            wipe[i] = 0u; /* the raw key does not stay on the stack */
        }
    }
    flexctl_arm(&ctl);
    hal_init(FLEXCTL_PARAMS_PERIOD_US);
    for (;;) {
        hal_wait_for_interrupt();
    }
}
