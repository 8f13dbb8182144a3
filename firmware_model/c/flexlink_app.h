/*
 * flexlink_app.h - the flexlink controller node as firmware: the C twin of hil/nodes/controller_node.py
 * (ControllerNode with the flexlink drive profile, hil/nodes/drives/flexlink.py), frame for frame.
 *
 * The board layer (hal.h; board/board_hil.c, board/board_drive.c, board/board_host.c) calls:
 *   flexlink_app_init             once, before interrupts are enabled;
 *   flexlink_app_on_frame         for every received CAN frame (HIL: a complete sample steps at once and
 *                                 the TorqueCommand goes out before this returns);
 *   flexlink_app_on_local_sample  (on-drive board) for the sample of the board's own encoder and ADC;
 *   flexlink_app_poll             the periodic work: the last step's telemetry, the sensor timeout, the
 *                                 heartbeat (ControllerNode.poll);
 *   flexlink_app_poll_due         whether the periodic work may run now (not while the authenticator of
 *                                 the answered sample is still due: the Python I/O loop defers it).
 * Everything is static (no allocation, no floating point, no recursion).
 */
#ifndef FLEXLINK_APP_H
#define FLEXLINK_APP_H

#include <stdint.h>

#ifndef FLEXLINK_NODE_ID
#define FLEXLINK_NODE_ID 0u /* the arm's node id 0..7: every flexlink id is the DBC id + it */
#endif
#ifndef FLEXLINK_APP_SENSOR_TIMEOUT_US
#define FLEXLINK_APP_SENSOR_TIMEOUT_US 50000u /* ControllerConfig.sensor_timeout_s default, 50 ms */
#endif
#define FLEXLINK_APP_PROTOCOL_VERSION 5u     /* hil/can/protocol.py PROTOCOL_VERSION */
#define FLEXLINK_APP_HEARTBEAT_PERIOD_US 100000u /* the DBC's HeartbeatController cycle time */
#define FLEXLINK_APP_PENDING_FRAMES 4u       /* hil/can/secoc.py PENDING_FRAMES */

/* Run-time settings in RAM (.data): a runner may overwrite them after boot (a lock-step run uses a sensor
 * timeout of 2 s, hil/nodes/controller_node.py LOCKSTEP_SENSOR_TIMEOUT_S). */
typedef struct {
    uint32_t sensor_timeout_us; /* no fresh sample for this long in RUN -> FAULT(SENSOR_TIMEOUT) */
} flexlink_app_config_t;

/* What the node counted (the names of ControllerNodeStats, FrameCounters, SecOcStats, LinkStats). */
typedef struct {
    uint32_t steps;
    uint32_t sensor_timeouts;
    uint32_t refused;
    uint32_t param_accepted;
    uint32_t param_refused;
    uint32_t mode_accepted;
    uint32_t mode_refused;
    /* frame counters */
    uint32_t sent;
    uint32_t send_dropped; /* no free TX mailbox */
    uint32_t received;
    uint32_t accepted;
    uint32_t foreign;
    uint32_t ignored;
    uint32_t wrong_length;
    uint32_t bad_crc;
    uint32_t repeated;
    uint32_t conflicting;
    uint32_t out_of_order;
    uint32_t lost;
    /* SecOC */
    uint32_t authenticated;
    uint32_t unauthenticated;
    uint32_t orphaned;
    uint32_t unanswered;
    /* the flexlink drive link */
    uint32_t incomplete_samples;
    uint32_t sensor_faults;
    uint32_t sensor_conflicts;
    uint32_t sensor_auth_failures;
    uint32_t resyncs;
    /* this firmware */
    uint32_t param_not_derivable; /* ParamCommands refused because the MCU does not re-derive gains */
    uint8_t key_provisioned;      /* 0: blank key page, the node refuses to arm */
    uint8_t state;                /* the node's controller state (FLEXCTL_STATE_*) */
    uint8_t nvm_status;           /* FLEXLINK_NVM_* of the trip counter at start-up (BLANK: no page, trip 0) */
    uint32_t trip;                /* the trip counter (protocol version 5, docs/security.md) */
} flexlink_app_stats_t;

extern flexlink_app_config_t flexlink_app_config;
extern flexlink_app_stats_t flexlink_app_stats;

/* 0 when the controller initialised, else the flexctl_init error (the node then never arms). */
int flexlink_app_init(void);

/* One received frame (id bit 31: extended; dlc 0..8) at now_us. */
void flexlink_app_on_frame(uint32_t id, uint8_t dlc, const uint8_t *data, uint32_t now_us);

/* The on-drive board's sample of this period: encoder counts, gauge_count strain readings (int16 each),
 * fresh: 0 when the conversion of this period did not complete (the sample is not stepped). */
void flexlink_app_on_local_sample(int32_t encoder_counts, const int16_t *strain_adc, int fresh, uint32_t now_us);

/* The periodic work at now_us (ControllerNode.poll). */
void flexlink_app_poll(uint32_t now_us);

/* Nonzero when the periodic work may run now: not while the SecOcAuth of the last answered sample is due. */
int flexlink_app_poll_due(void);

#endif /* FLEXLINK_APP_H */
