/*
 * flexlink_app.c - the flexlink controller node (flexlink_app.h): the C twin of
 * hil/nodes/controller_node.py with the flexlink drive profile (hil/nodes/drives/flexlink.py).
 *
 * Receive path (flexlink_app_on_frame): a frame of the drive profile (SensorFrame, SensorStrain,
 * HeartbeatPlant) is E2E-checked (CRC, 4-bit rolling counter) and a complete sample is stepped at once:
 * TorqueCommand first, carrying the plant's sample counter and the stop request of protocol v4 (SS2 in
 * every state but RUN); the sample's SecOcAuth is checked after that answer (docs/security.md), a failed
 * one is UNTRUSTED: FAULT and a stop at once. Host frames (ModeCommand, Setpoint, ParamCommand) wait for
 * their SecOcAuth (the last FLEXLINK_APP_PENDING_FRAMES of each, newest tried first); authenticated,
 * Setpoint sets the setpoint, ModeCommand enables/disables/... and is answered with a ParamAck
 * (request 3; reset_weights: request 2), ParamCommand is answered with a ParamAck (request 1).
 * Periodic path (flexlink_app_poll): the last step's telemetry (TelemetryCost/Status/Timing), the sensor
 * timeout in RUN, the heartbeat every 100 ms (at once after a state change).
 *
 * Security call sites (one each, for the NVM freshness and authenticated-torque work of protocol v5):
 * security_init (key and freshness state at start-up), security_verify (every MAC check),
 * security_resync (the host's authenticated reset of the sample stream).
 *
 * Differences from the Python node, all forced by an MCU without floating point (PORTING.md):
 *  - ParamCommand: the id, the range of ControllerConfig and the state are checked as in Python, but a
 *    valid command in INIT/READY is answered REFUSED (counted in param_not_derivable): re-deriving the
 *    fixed-point gains from a physical value is the host tool's job (FixedParams.from_config).
 *  - No reception-age (stale) check: the node is built with max_age_s None, as the CLI's default.
 *  - TelemetryTiming.step_time_us is the board's microsecond clock around flexctl_step.
 */
#include <stddef.h>
#include <stdint.h>

#include "flexctl.h"
#include "flexctl_params.h"
#include "flexlink_app.h"
#include "flexlink_can.h"
#include "flexlink_e2e.h"
#include "flexlink_nvm.h"
#include "flexlink_secoc.h"
#include "hal.h"

#define FRAME_BYTES 8u
#define NODE_ID ((uint32_t)FLEXLINK_NODE_ID)
#define ID_OF(base) ((uint32_t)(base) + NODE_ID)
#define MODE_ID ID_OF(FLEXLINK_CAN_MODE_COMMAND_FRAME_ID)
#define TORQUE_ID ID_OF(FLEXLINK_CAN_TORQUE_COMMAND_FRAME_ID)
#define SENSOR_ID ID_OF(FLEXLINK_CAN_SENSOR_FRAME_FRAME_ID)
#define STRAIN_ID ID_OF(FLEXLINK_CAN_SENSOR_STRAIN_FRAME_ID)
#define SETPOINT_ID ID_OF(FLEXLINK_CAN_SETPOINT_FRAME_ID)
#define PARAM_ID ID_OF(FLEXLINK_CAN_PARAM_COMMAND_FRAME_ID)
#define COST_ID ID_OF(FLEXLINK_CAN_TELEMETRY_COST_FRAME_ID)
#define STATUS_ID ID_OF(FLEXLINK_CAN_TELEMETRY_STATUS_FRAME_ID)
#define TIMING_ID ID_OF(FLEXLINK_CAN_TELEMETRY_TIMING_FRAME_ID)
#define ACK_ID ID_OF(FLEXLINK_CAN_PARAM_ACK_FRAME_ID)
#define HEARTBEAT_ID ID_OF(FLEXLINK_CAN_HEARTBEAT_CONTROLLER_FRAME_ID)
#define PLANT_HEARTBEAT_ID ID_OF(FLEXLINK_CAN_HEARTBEAT_PLANT_FRAME_ID)
#define AUTH_ID ID_OF(FLEXLINK_CAN_SEC_OC_AUTH_FRAME_ID)

#define BASE_ID_MASK 0x7F8u
#define NODE_ID_MASK 0x007u
#define FIRST_BASE_ID 0x680u /* the DBC's ids: every multiple of 8 in 0x680..0x6F8 is a message */
#define LAST_BASE_ID 0x6F8u

#define E2E_MAX_DELTA 3u
#define TELEMETRY_MIN_PERIOD_US 8000u  /* controller_node.py TELEMETRY_MIN_PERIOD_S */
#define SENSOR_AUTH_MIN_PERIOD_US 2000u /* secoc.py SENSOR_AUTH_MIN_PERIOD_S */
#define PERIOD_US ((uint32_t)FLEXCTL_PARAMS_PERIOD_US)
#define TELEMETRY_EVERY ((TELEMETRY_MIN_PERIOD_US + PERIOD_US - 1u) / PERIOD_US)
#define AUTH_EVERY ((SENSOR_AUTH_MIN_PERIOD_US + PERIOD_US - 1u) / PERIOD_US)
#define TORQUE_AUTH_MIN_PERIOD_US 4000u /* secoc.py TORQUE_AUTH_MIN_PERIOD_S (protocol version 5) */
#define TORQUE_AUTH_EVERY ((TORQUE_AUTH_MIN_PERIOD_US + PERIOD_US - 1u) / PERIOD_US)
#define SYNC_EVERY_HEARTBEATS 10u /* controller_node.py SYNC_EVERY_HEARTBEATS: the trip sync */
#define GAUGES ((uint32_t)FLEXCTL_PARAMS_GAUGE_COUNT)
#define COST_FULL_SCALE 65535u /* round(6.5535 * 1e4) */

/* The secured streams of this node (SecOcAuth secured_message code - 1, the DBC's value table). */
#define STREAM_MODE 0u
#define STREAM_PARAM 1u
#define STREAM_SETPOINT 2u
#define STREAM_SENSOR 3u
#define STREAMS 4u

/* E2E streams the decoder checks. */
#define E2E_MODE 0u
#define E2E_SETPOINT 1u
#define E2E_PARAM 2u
#define E2E_AUTH 3u
#define E2E_SENSOR 4u
#define E2E_STRAIN 5u
#define E2E_PLANT_HEARTBEAT 6u
#define E2E_STREAMS 7u

/* TX rolling counters, one per sent message. */
#define TX_TORQUE 0u
#define TX_COST 1u
#define TX_STATUS 2u
#define TX_TIMING 3u
#define TX_ACK 4u
#define TX_HEARTBEAT 5u
#define TX_AUTH 6u /* the node's own SecOcAuth frames (protocol version 5) */
#define TX_STREAMS 7u

typedef struct {
    uint8_t n_frames;
    uint8_t data[FLEXLINK_SECOC_MAX_FRAMES * FRAME_BYTES];
} secured_t;

typedef struct {
    secured_t pending[FLEXLINK_APP_PENDING_FRAMES]; /* oldest first */
    uint8_t count;
    flexlink_secoc_freshness_t freshness;
} stream_t;

typedef struct {
    /* node */
    uint8_t state;
    uint8_t learning_enabled;
    int32_t setpoint_counts;
    uint32_t last_sample_counter;
    uint8_t have_last_sensor;
    uint32_t last_sensor_us;
    uint8_t telemetry_pending;
    uint32_t telemetry_step;
    uint32_t telemetry_sample_counter;
    uint32_t telemetry_step_us;
    uint8_t started;
    uint32_t start_us;
    uint32_t next_heartbeat_us;
    uint8_t auth_due; /* the answered sample's SecOcAuth has not come yet */
    uint8_t have_stop_named;
    uint32_t stop_named; /* the sample the last stop sent at once named, until the next step (ControllerNode._stop_named) */
    /* freshness that survives a reset (protocol version 5) */
    uint32_t trip;      /* the trip counter (flexlink_nvm.h; 0: no NVM page) */
    uint64_t torque_fv; /* the FV of the last authenticated TorqueCommand */
    uint32_t heartbeats;
    uint8_t freshness_ok; /* 0: the NVM page failed (a write, the counter exhausted): the node refuses to arm */
    /* flexlink drive link */
    uint8_t have_samples; /* SampleCounterTracker.value is not None */
    uint32_t sample_counter;
    uint8_t have_sensor;  /* a SensorFrame waits for its SensorStrain */
    uint8_t sensor[FRAME_BYTES];
    uint8_t resync_pending;
    uint32_t local_sample_counter; /* on-drive board: the sample number */
    /* protocol */
    flexlink_e2e_checker_t e2e[E2E_STREAMS];
    uint8_t tx_counter[TX_STREAMS];
    stream_t streams[STREAMS];
} node_t;

flexlink_app_config_t flexlink_app_config = {FLEXLINK_APP_SENSOR_TIMEOUT_US};
flexlink_app_stats_t flexlink_app_stats;

static flexctl_t ctl;
static node_t node;
static flexlink_secoc_key_t secoc_key; /* expanded from hal_secoc_key() at start-up */

/* ---- small helpers ------------------------------------------------------------------------------ */

static void copy_bytes(uint8_t *dst, const uint8_t *src, uint32_t n)
{
    uint32_t i;
    for (i = 0u; i < n; ++i) {
        dst[i] = src[i];
    }
}

static uint8_t controller_state(void)
{
    flexctl_status_t status;
    flexctl_get_status(&ctl, &status);
    return status.state;
}

/* ControllerNode._start: the first frame or poll starts the uptime and makes the heartbeat due. */
static void start(uint32_t now_us)
{
    if (node.started == 0u) {
        node.started = 1u;
        node.start_us = now_us;
        node.next_heartbeat_us = now_us;
    }
}

/* ControllerNode._set_state: a change is announced by a heartbeat at the next poll. */
static void set_state(uint8_t state)
{
    if (state != node.state) {
        node.state = state;
        flexlink_app_stats.state = state;
        node.next_heartbeat_us = node.start_us;
    }
}

static void send(uint32_t id, const uint8_t data[FRAME_BYTES])
{
    flexlink_app_stats.sent++;
    if (hal_can_send(id, data) == 0) {
        flexlink_app_stats.send_dropped++;
    }
}

/* E2E protection with the message's rolling counter (Encoder._next_counter), then send. */
static void send_protected(uint32_t tx, uint32_t id, uint8_t data[FRAME_BYTES])
{
    flexlink_e2e_protect((uint16_t)id, data, node.tx_counter[tx]);
    node.tx_counter[tx] = (uint8_t)((node.tx_counter[tx] + 1u) % FLEXLINK_E2E_COUNTER_MODULUS);
    send(id, data);
}

/* ---- security call sites ---------------------------------------------------------------------- */

/* Start-up, before anything is accepted: the trip counter advanced in the board's NVM page (ControllerNode's
 * freshness). No page (hal_nvm_driver NULL) or a blank one (never commissioned): trip 0, the freshness of
 * protocol version 4; a page that cannot be written or a counter at its maximum: the node refuses to arm. */
static void security_trip(void)
{
    const flexlink_nvm_driver_t *driver = hal_nvm_driver();
    flexlink_nvm_counter_t counter;
    int status = FLEXLINK_NVM_BLANK;
    node.trip = 0u;
    if (driver != NULL) {
        status = flexlink_nvm_open(&counter, driver);
        if (status == FLEXLINK_NVM_OK) {
            status = flexlink_nvm_advance(&counter);
        }
        if (status == FLEXLINK_NVM_OK) {
            node.trip = counter.value;
        }
    }
    node.freshness_ok = (uint8_t)(((status == FLEXLINK_NVM_OK) || (status == FLEXLINK_NVM_BLANK)) ? 1u : 0u);
    flexlink_app_stats.nvm_status = (uint8_t)status;
    flexlink_app_stats.trip = node.trip;
}

/* Start-up: the provisioned key, every stream's freshness state empty in the trip. Returns nonzero when
 * provisioned. */
static int security_init(void)
{
    uint8_t raw[FLEXLINK_SECOC_KEY_BYTES];
    volatile uint8_t *const wipe = raw; /* volatile: the compiler must not drop the dead stores */
    uint32_t i;
    int provisioned = hal_secoc_key(raw);
    flexlink_secoc_init(&secoc_key, raw);
    for (i = 0u; i < FLEXLINK_SECOC_KEY_BYTES; ++i) {
        wipe[i] = 0u; /* the raw key does not stay on the stack */
    }
    security_trip();
    for (i = 0u; i < STREAMS; ++i) {
        flexlink_secoc_freshness_start(&node.streams[i].freshness, node.trip);
    }
    node.torque_fv = flexlink_secoc_trip_fv(node.trip, 0u);
    return provisioned;
}

/* Every MAC check: 1 when mac authenticates the frames (the stream's freshness then moves). */
static int security_verify(uint32_t stream, uint32_t data_id, const secured_t *secured, uint16_t freshness,
                           uint32_t mac)
{
    return flexlink_secoc_verify_in_trip(&secoc_key, &node.streams[stream].freshness, node.trip, (uint16_t)data_id,
                                         secured->data, secured->n_frames, freshness, mac);
}

/* SecOcReceiver.forget: start a stream afresh (the host's authenticated reset). */
static void security_resync(uint32_t stream)
{
    stream_t *s = &node.streams[stream];
    flexlink_app_stats.unanswered += s->count;
    s->count = 0u;
    flexlink_secoc_freshness_start(&s->freshness, node.trip);
}

/* SecOcReceiver.offer: a secured message waits for its authenticator (the oldest is dropped when full). */
static void offer(uint32_t stream, const uint8_t *frames, uint32_t n_frames)
{
    stream_t *s = &node.streams[stream];
    secured_t *slot;
    if (s->count >= FLEXLINK_APP_PENDING_FRAMES) {
        uint32_t i;
        for (i = 1u; i < FLEXLINK_APP_PENDING_FRAMES; ++i) {
            s->pending[i - 1u] = s->pending[i];
        }
        s->count--;
        flexlink_app_stats.unanswered++;
    }
    slot = &s->pending[s->count];
    slot->n_frames = (uint8_t)n_frames;
    copy_bytes(slot->data, frames, n_frames * FRAME_BYTES);
    s->count++;
}

/* SecOcReceiver.verify of one stream: 1 and the frames in *out when auth authenticates one of the pending
 * frames (newest first); 0 otherwise, *rejected 1 when frames were waiting and none matched. */
static int verify(uint32_t stream, uint32_t data_id, const struct flexlink_can_sec_oc_auth_t *auth, secured_t *out,
                  int *rejected)
{
    stream_t *s = &node.streams[stream];
    uint32_t i;
    *rejected = 0;
    if (s->count == 0u) {
        flexlink_app_stats.orphaned++;
        return 0;
    }
    for (i = s->count; i > 0u; --i) {
        if (security_verify(stream, data_id, &s->pending[i - 1u], auth->freshness, auth->mac) != 0) {
            uint32_t j;
            *out = s->pending[i - 1u];
            for (j = i; j < s->count; ++j) {
                s->pending[j - 1u] = s->pending[j];
            }
            s->count--;
            flexlink_app_stats.authenticated++;
            return 1;
        }
    }
    *rejected = 1;
    flexlink_app_stats.unauthenticated++;
    return 0;
}

/* ---- frames the node sends -------------------------------------------------------------------- */

/* One SecOcAuth of this node (protocol version 5): the secured message's code, the FV's low 16 bits, the MAC. */
static void send_auth(uint8_t code, uint16_t freshness, uint32_t mac)
{
    struct flexlink_can_sec_oc_auth_t f;
    uint8_t data[FRAME_BYTES];
    f.crc = 0u;
    f.counter = 0u;
    f.secured_message = code;
    f.freshness = freshness;
    f.mac = mac;
    (void)flexlink_can_sec_oc_auth_pack(data, &f, sizeof data);
    send_protected(TX_AUTH, AUTH_ID, data);
}

/* ControllerNode._torque_frames: the TorqueCommand, and its SecOcAuth right behind it for one sample in
 * TORQUE_AUTH_EVERY or when always (a stop sent at once). */
static void send_torque(int16_t torque_q15, uint8_t state, uint32_t sample_counter, int always)
{
    struct flexlink_can_torque_command_t f;
    uint8_t data[FRAME_BYTES];
    f.crc = 0u;
    f.counter = 0u;
    f.controller_state = state;
    f.torque_q15 = torque_q15;
    f.sample_counter = (uint16_t)(sample_counter & 0xFFFFu);
    f.fault_code = FLEXLINK_CAN_TORQUE_COMMAND_FAULT_CODE_NONE_CHOICE;
    if (state == (uint8_t)FLEXCTL_STATE_FAULT) {
        flexctl_status_t status;
        flexctl_get_status(&ctl, &status);
        f.fault_code = status.fault_code;
    }
    f.learning_enabled = node.learning_enabled;
    f.torque_saturated = (uint8_t)(((torque_q15 == INT16_MAX) || (torque_q15 == INT16_MIN)) ? 1u : 0u);
    /* protocol v4 (docs/safety.md): SS2 in every state but RUN */
    f.stop_request = (uint8_t)((state == (uint8_t)FLEXCTL_STATE_RUN) ? FLEXLINK_CAN_TORQUE_COMMAND_STOP_REQUEST_NONE_CHOICE
                                                                     : FLEXLINK_CAN_TORQUE_COMMAND_STOP_REQUEST_SS2_CHOICE);
    (void)flexlink_can_torque_command_pack(data, &f, sizeof data);
    hal_set_torque_q15(torque_q15);
    send_protected(TX_TORQUE, TORQUE_ID, data); /* data now carries its CRC and counter: what is authenticated */
    const uint32_t counter16 = sample_counter & 0xFFFFu; /* the sample_counter on the wire */
    /* cppcheck-suppress moduloofone ; 1 down to 4 ms, more at shorter periods */
    if ((always != 0) || ((counter16 % TORQUE_AUTH_EVERY) == 0u)) {
        node.torque_fv++;
        send_auth(FLEXLINK_CAN_SEC_OC_AUTH_SECURED_MESSAGE_TORQUE_COMMAND_CHOICE, (uint16_t)(node.torque_fv & 0xFFFFu),
                  flexlink_secoc_mac(&secoc_key, (uint16_t)TORQUE_ID, data, 1u, node.torque_fv));
    }
}

static void send_ack(uint8_t request, uint8_t param_id, int32_t value, uint8_t result)
{
    struct flexlink_can_param_ack_t f;
    uint8_t data[FRAME_BYTES];
    f.crc = 0u;
    f.counter = 0u;
    f.request = request;
    f.param_id = param_id;
    f.result = result;
    f.param_value = value;
    (void)flexlink_can_param_ack_pack(data, &f, sizeof data);
    send_protected(TX_ACK, ACK_ID, data);
}

/* ControllerNode._param_ack: count the outcome of a parameter or weight command, send its ParamAck. */
static void param_ack(uint8_t request, uint8_t param_id, int32_t value, uint8_t result)
{
    if (result == FLEXLINK_CAN_PARAM_ACK_RESULT_ACCEPTED_CHOICE) {
        flexlink_app_stats.param_accepted++;
    } else {
        flexlink_app_stats.param_refused++;
        flexlink_app_stats.refused++;
    }
    send_ack(request, param_id, value, result);
}

/* A cost term in the telemetry's 1e-4 units: round-half-even(cost / 2^S * 1e4) clamped to 0..65535, as
 * round(min(6.5535, max(0, cost)) * 1e4) in Python (cost_qs * 1e4 is exact in a double). */
static uint16_t cost_units(int32_t cost_qs, uint32_t frac_bits)
{
    uint64_t scaled;
    uint64_t q;
    uint64_t rem;
    uint64_t half = 1u;
    if (cost_qs <= 0) {
        return 0u;
    }
    scaled = (uint64_t)(uint32_t)cost_qs * 10000u;
    q = scaled >> frac_bits;
    rem = scaled - (q << frac_bits);
    half <<= (frac_bits - 1u);
    if ((rem > half) || ((rem == half) && ((q & 1u) != 0u))) {
        q++;
    }
    return (q > COST_FULL_SCALE) ? (uint16_t)COST_FULL_SCALE : (uint16_t)q;
}

/* ControllerNode._telemetry_frames, built now (the status of now): into out[3] when this step's set is
 * due; returns how many (0 or 3). */
static uint32_t build_telemetry(uint8_t out[3][FRAME_BYTES])
{
    flexctl_status_t t;
    struct flexlink_can_telemetry_cost_t cost;
    struct flexlink_can_telemetry_status_t status;
    struct flexlink_can_telemetry_timing_t timing;
    if (node.telemetry_pending == 0u) {
        return 0u;
    }
    node.telemetry_pending = 0u;
    /* cppcheck-suppress moduloofone ; 1 at the paper's 8 ms, more at shorter periods */
    if (((node.telemetry_step - 1u) % TELEMETRY_EVERY) != 0u) {
        return 0u;
    }
    flexctl_get_status(&ctl, &t);
    cost.crc = 0u;
    cost.counter = 0u;
    cost.cost_tip_error = cost_units(t.cost_tip_qs, t.signal_frac_bits);
    cost.cost_torque = cost_units(t.cost_torque_qs, t.signal_frac_bits);
    cost.cost_velocity = cost_units(t.cost_velocity_qs, t.signal_frac_bits);
    status.crc = 0u;
    status.counter = 0u;
    status.controller_state = t.state;
    status.fault_code = t.fault_code;
    status.learning_enabled = t.learning_enabled;
    status.weight_checksum = t.weight_crc32;
    status.torque_saturation_count = (uint8_t)(t.torque_clamps & 0xFFu);
    timing.crc = 0u;
    timing.counter = 0u;
    timing.step_time_us = (node.telemetry_step_us > 65535u) ? 65535u : (uint16_t)node.telemetry_step_us;
    timing.sample_counter = (uint16_t)(node.telemetry_sample_counter & 0xFFFFu);
    timing.arithmetic_saturation_count = (uint16_t)(t.saturations & 0xFFFFu);
    (void)flexlink_can_telemetry_cost_pack(out[0], &cost, FRAME_BYTES);
    (void)flexlink_can_telemetry_status_pack(out[1], &status, FRAME_BYTES);
    (void)flexlink_can_telemetry_timing_pack(out[2], &timing, FRAME_BYTES);
    return 3u;
}

static void send_telemetry(uint8_t frames[3][FRAME_BYTES], uint32_t n)
{
    if (n == 3u) {
        send_protected(TX_COST, COST_ID, frames[0]);
        send_protected(TX_STATUS, STATUS_ID, frames[1]);
        send_protected(TX_TIMING, TIMING_ID, frames[2]);
    }
}

static void send_heartbeat(uint32_t now_us)
{
    struct flexlink_can_heartbeat_controller_t f;
    uint8_t data[FRAME_BYTES];
    node.next_heartbeat_us = now_us + FLEXLINK_APP_HEARTBEAT_PERIOD_US;
    f.crc = 0u;
    f.counter = 0u;
    f.node_state = node.state;
    f.protocol_version = (uint8_t)FLEXLINK_APP_PROTOCOL_VERSION;
    f.uptime_ms = ((now_us - node.start_us) + 500u) / 1000u;
    (void)flexlink_can_heartbeat_controller_pack(data, &f, sizeof data);
    send_protected(TX_HEARTBEAT, HEARTBEAT_ID, data);
    node.heartbeats++; /* the first two and every SYNC_EVERY_HEARTBEATS-th carry the trip sync */
    if ((node.heartbeats == 2u) || (((node.heartbeats - 1u) % SYNC_EVERY_HEARTBEATS) == 0u)) {
        send_auth(FLEXLINK_CAN_SEC_OC_AUTH_SECURED_MESSAGE_HEARTBEAT_CONTROLLER_CHOICE, (uint16_t)(node.trip & 0xFFFFu),
                  flexlink_secoc_sync_mac(&secoc_key, (uint16_t)HEARTBEAT_ID, data, node.trip));
    }
}

/* ControllerNode._stop_frames: one TorqueCommand at once carrying the stop of the controller's state,
 * naming the sample after the last one answered (stops with no sample in between name the same one: the plant
 * takes a stop after a stop as the next state); that sample, when it is the next one stepped, gets no
 * TorqueCommand of its own in any state (step: the plant may have taken the stop as its answer, and a different
 * RUN answer to it is the plant's "second sender" latch). */
static void send_stop(void)
{
    node.have_stop_named = 1u;
    node.stop_named = (node.last_sample_counter + 1u) & 0xFFFFu;
    send_torque(0, controller_state(), node.stop_named, 1);
}

/* ---- the control step ------------------------------------------------------------------------- */

/* ControllerNode._step/_run_step: the previous step's telemetry if no poll came in between (built before
 * this step, sent after the torque frame), the step, the TorqueCommand answering sample_counter. */
static void step(int32_t encoder_counts, const int16_t *strain_adc, uint32_t sample_counter)
{
    uint8_t unsent[3][FRAME_BYTES];
    uint32_t n_unsent = build_telemetry(unsent);
    flexctl_measurement_t m;
    flexctl_command_t cmd;
    uint32_t started_us;
    uint32_t zero_clamps = 0u; /* 1 when the encoder zero took the counts beyond int32 (clamped) */
    uint32_t i;
    /* counted from the calibration's encoder zero (flexlink deploy calibrate, [calibration] encoder_zero_counts;
     * the Python node's DriveLink.encoder_zero_counts) */
    m.encoder_counts = flexctl_sat32((int64_t)encoder_counts - (int64_t)FLEXCTL_PARAMS_ENCODER_ZERO_COUNTS, &zero_clamps);
    m.setpoint_counts = node.setpoint_counts;
    m.tip_truth_counts = 0;
    for (i = 0u; i < FLEXCTL_MAX_GAUGES; ++i) {
        m.strain_adc[i] = (i < GAUGES) ? strain_adc[i] : (int16_t)0;
    }
    started_us = hal_now_us();
    flexctl_step(&ctl, &m, &cmd);
    node.telemetry_step_us = hal_now_us() - started_us;
    node.last_sample_counter = sample_counter;
    flexlink_app_stats.steps++;
    node.telemetry_pending = 1u;
    node.telemetry_step = flexlink_app_stats.steps;
    node.telemetry_sample_counter = sample_counter;
    set_state(cmd.state);
    if ((node.have_stop_named == 0u) || (sample_counter != node.stop_named)) {
        send_torque(cmd.torque_q15, cmd.state, sample_counter, 0); /* else the stop sent at once answered it */
    }
    node.have_stop_named = 0u;
    send_telemetry(unsent, n_unsent);
}

/* ControllerNode._sensor_fault: no trustworthy sample (a second sender, a failed authenticator). */
static void sensor_fault(void)
{
    if (node.state != (uint8_t)FLEXCTL_STATE_FAULT) {
        flexctl_sensor_timeout(&ctl);
        set_state(controller_state());
        send_stop();
    }
}

/* ---- the flexlink drive link ------------------------------------------------------------------ */

/* SampleCounterTracker.update: the plant's 16-bit sample counter from the 4-bit rolling counter. */
static uint32_t track_sample(uint8_t counter)
{
    if (node.have_samples == 0u) {
        node.have_samples = 1u;
        node.sample_counter = counter;
    } else {
        uint32_t delta = ((uint32_t)counter + FLEXLINK_E2E_COUNTER_MODULUS - (node.sample_counter & 0x0Fu))
                         % FLEXLINK_E2E_COUNTER_MODULUS;
        node.sample_counter = (node.sample_counter + delta) & 0xFFFFu;
    }
    return node.sample_counter;
}

/* FlexlinkLink._sample: the complete sample (SensorFrame in node.sensor; with more than one gauge the
 * SensorStrain frame strain_frame and its readings, gauges 1.., in extra_strain). */
static void complete_sample(const uint8_t *strain_frame, const int16_t *extra_strain)
{
    struct flexlink_can_sensor_frame_t s;
    int16_t adc[FLEXCTL_MAX_GAUGES] = {0, 0, 0, 0};
    uint32_t sample_counter;
    uint32_t i;
    node.have_sensor = 0u;
    (void)flexlink_can_sensor_frame_unpack(&s, node.sensor, FRAME_BYTES);
    sample_counter = track_sample(s.counter);
    /* cppcheck-suppress moduloofone ; 1 at the paper's 8 ms, more at shorter periods */
    if ((sample_counter % AUTH_EVERY) == 0u) {
        uint8_t frames[FLEXLINK_SECOC_MAX_FRAMES * FRAME_BYTES];
        uint32_t n = 1u;
        copy_bytes(frames, node.sensor, FRAME_BYTES);
        if (GAUGES > 1u) {
            copy_bytes(&frames[FRAME_BYTES], strain_frame, FRAME_BYTES);
            n = 2u;
        }
        offer(STREAM_SENSOR, frames, n);
        node.auth_due = 1u;
    }
    adc[0] = s.strain_adc_0;
    for (i = 1u; i < GAUGES; ++i) {
        adc[i] = extra_strain[i - 1u];
    }
    step(s.encoder_counts, adc, sample_counter);
}

static void on_sensor(const uint8_t *data)
{
    struct flexlink_can_sensor_frame_t s;
    if (node.have_sensor != 0u) {
        flexlink_app_stats.incomplete_samples++;
    }
    copy_bytes(node.sensor, data, FRAME_BYTES);
    node.have_sensor = 1u;
    (void)flexlink_can_sensor_frame_unpack(&s, data, FRAME_BYTES);
    if ((s.encoder_fault != 0u) || (s.strain_fault != 0u)) {
        /* FlexlinkLink._flagged_sample: not stepped; its authenticator is still checked */
        flexlink_app_stats.sensor_faults++;
        node.have_sensor = 0u;
        /* cppcheck-suppress moduloofone */
        if ((track_sample(s.counter) % AUTH_EVERY) == 0u) {
            offer(STREAM_SENSOR, data, 1u);
        }
    } else if (GAUGES == 1u) {
        static const int16_t no_strain[FLEXCTL_MAX_GAUGES - 1u] = {0, 0, 0};
        complete_sample(data, no_strain);
    } else {
        /* waits for its SensorStrain */
    }
}

static void on_strain(const uint8_t *data)
{
    struct flexlink_can_sensor_strain_t g;
    int16_t extra[FLEXCTL_MAX_GAUGES - 1u];
    (void)flexlink_can_sensor_strain_unpack(&g, data, FRAME_BYTES);
    if ((node.have_sensor == 0u) || ((node.sensor[1] & 0x0Fu) != g.counter)) {
        flexlink_app_stats.incomplete_samples++;
        return;
    }
    extra[0] = g.strain_adc_1;
    extra[1] = g.strain_adc_2;
    extra[2] = g.strain_adc_3;
    complete_sample(data, extra);
}

/* FlexlinkLink._on_heartbeat: after a host reset, the plant's sample number from its uptime. */
static void on_plant_heartbeat(const uint8_t *data)
{
    struct flexlink_can_heartbeat_plant_t h;
    (void)flexlink_can_heartbeat_plant_unpack(&h, data, FRAME_BYTES);
    if (node.resync_pending != 0u) {
        /* round-half-even(uptime_ms / period_ms) mod 2^16 */
        uint64_t num = (uint64_t)h.uptime_ms * 1000u;
        uint64_t q = num / PERIOD_US;
        uint64_t rem = num - (q * PERIOD_US);
        if (((2u * rem) > PERIOD_US) || (((2u * rem) == PERIOD_US) && ((q & 1u) != 0u))) {
            q++;
        }
        node.have_samples = 1u;
        node.sample_counter = (uint32_t)(q & 0xFFFFu);
        node.resync_pending = 0u;
        flexlink_app_stats.resyncs++;
    }
}

/* FlexlinkLink.on_auth + ControllerNode._on_event: the authenticator of a sensor sample. */
static void on_sensor_auth(const struct flexlink_can_sec_oc_auth_t *auth, uint32_t now_us)
{
    secured_t frames;
    int rejected;
    node.auth_due = 0u;
    if (verify(STREAM_SENSOR, SENSOR_ID, auth, &frames, &rejected) != 0) {
        if ((frames.data[1] & 0x30u) == 0u) { /* no encoder_fault / strain_fault flag: FRESH */
            node.have_last_sensor = 1u;
            node.last_sensor_us = now_us;
        }
    } else if (rejected != 0) {
        flexlink_app_stats.sensor_auth_failures++;
        node.have_sensor = 0u;
        sensor_fault();
    } else {
        /* orphaned: nothing waited */
    }
}

/* ---- host commands ---------------------------------------------------------------------------- */

/* ControllerNode._resync: forget every E2E stream's counter and the drive link's sample history. */
static void resync(void)
{
    uint32_t i;
    for (i = 0u; i < E2E_STREAMS; ++i) {
        node.e2e[i].have_last = 0u;
        node.e2e[i].candidate_run = 0u;
    }
    node.have_samples = 0u;
    node.have_sensor = 0u;
    security_resync(STREAM_SENSOR);
    node.resync_pending = 1u;
}

static int mode_expected(uint8_t command, uint8_t state)
{
    int expected = 1;
    if (command == FLEXLINK_CAN_MODE_COMMAND_COMMAND_ENABLE_CHOICE) {
        if (state != (uint8_t)FLEXCTL_STATE_RUN) {
            expected = 0;
        }
    } else if ((command == FLEXLINK_CAN_MODE_COMMAND_COMMAND_DISABLE_CHOICE)
               || (command == FLEXLINK_CAN_MODE_COMMAND_COMMAND_RESET_CHOICE)) {
        if ((state != (uint8_t)FLEXCTL_STATE_INIT) && (state != (uint8_t)FLEXCTL_STATE_READY)) {
            expected = 0;
        }
    } else {
        /* any state */
    }
    return expected;
}

/* ControllerNode._apply_mode: an authenticated ModeCommand, carried out and answered; the last step's telemetry
 * first, if not sent yet (it reports the state that step left, whenever the command comes). */
static void apply_mode(const uint8_t *data, uint32_t now_us)
{
    struct flexlink_can_mode_command_t f;
    uint8_t telemetry[3][FRAME_BYTES];
    uint32_t n;
    uint8_t command;
    uint8_t result;
    n = build_telemetry(telemetry);
    send_telemetry(telemetry, n);
    (void)flexlink_can_mode_command_unpack(&f, data, FRAME_BYTES);
    command = f.command;
    switch (command) {
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_ENABLE_CHOICE:
        if ((flexlink_app_stats.key_provisioned != 0u) && (node.freshness_ok != 0u)) { /* else it refuses to arm */
            flexctl_enable(&ctl);
        }
        node.have_last_sensor = 1u;
        node.last_sensor_us = now_us;
        break;
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_DISABLE_CHOICE:
        flexctl_disable(&ctl); /* the next answer carries the stop request */
        break;
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_LEARNING_ON_CHOICE:
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_LEARNING_OFF_CHOICE:
        node.learning_enabled = (command == FLEXLINK_CAN_MODE_COMMAND_COMMAND_LEARNING_ON_CHOICE) ? 1u : 0u;
        flexctl_set_learning(&ctl, (int)node.learning_enabled);
        break;
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_RESET_CHOICE:
        flexctl_reset(&ctl);
        resync();
        send_stop(); /* at once, authenticated: the non-RUN answer a latched plant re-arms after (version 5) */
        break;
    case FLEXLINK_CAN_MODE_COMMAND_COMMAND_RESET_WEIGHTS_CHOICE:
        result = (uint8_t)((flexctl_reset_weights(&ctl) == FLEXCTL_OK) ? FLEXLINK_CAN_PARAM_ACK_RESULT_ACCEPTED_CHOICE
                                                                        : FLEXLINK_CAN_PARAM_ACK_RESULT_REFUSED_CHOICE);
        param_ack(FLEXLINK_CAN_PARAM_ACK_REQUEST_RESET_WEIGHTS_CHOICE, 0u, 0, result);
        return;
    default:
        flexlink_app_stats.refused++;
        flexlink_app_stats.mode_refused++;
        send_ack(FLEXLINK_CAN_PARAM_ACK_REQUEST_MODE_COMMAND_CHOICE, command, (int32_t)node.state,
                 FLEXLINK_CAN_PARAM_ACK_RESULT_INVALID_CHOICE);
        return;
    }
    set_state(controller_state());
    if (mode_expected(command, node.state) != 0) {
        flexlink_app_stats.mode_accepted++;
        result = FLEXLINK_CAN_PARAM_ACK_RESULT_ACCEPTED_CHOICE;
    } else {
        flexlink_app_stats.mode_refused++;
        result = FLEXLINK_CAN_PARAM_ACK_RESULT_REFUSED_CHOICE;
    }
    send_ack(FLEXLINK_CAN_PARAM_ACK_REQUEST_MODE_COMMAND_CHOICE, command, (int32_t)node.state, result);
}

/* ControllerConfig's range of run-time parameter param_id (1..9) in raw 1e-6 units (config.py
 * __post_init__): 1 when raw is in it; 0 for an unknown id. */
static int param_in_range(uint8_t param_id, int32_t raw)
{
    int ok = 0;
    switch (param_id) {
    case FLEXLINK_CAN_PARAM_COMMAND_PARAM_ID_Q_CHOICE:
    case FLEXLINK_CAN_PARAM_COMMAND_PARAM_ID_R_CHOICE:
    case FLEXLINK_CAN_PARAM_COMMAND_PARAM_ID_S_CHOICE:
    case FLEXLINK_CAN_PARAM_COMMAND_PARAM_ID_STRAIN_RATE_WEIGHT_CHOICE:
        if (raw >= 0) { /* 0 .. 1e6 */
            ok = 1;
        }
        break;
    case FLEXLINK_CAN_PARAM_COMMAND_PARAM_ID_C1B_CHOICE:
    case FLEXLINK_CAN_PARAM_COMMAND_PARAM_ID_C2B_CHOICE:
    case FLEXLINK_CAN_PARAM_COMMAND_PARAM_ID_C3B_CHOICE:
        ok = 1; /* -1e6 .. 1e6: every raw int32 */
        break;
    case FLEXLINK_CAN_PARAM_COMMAND_PARAM_ID_TIP_BLEND_CHOICE:
        if ((raw >= 0) && (raw <= 1000000)) { /* 0 .. 1 */
            ok = 1;
        }
        break;
    case FLEXLINK_CAN_PARAM_COMMAND_PARAM_ID_LEARNING_RATE_CHOICE:
        if ((raw >= 1) && (raw <= 100000000)) { /* 1e-9 .. 100 */
            ok = 1;
        }
        break;
    default:
        break;
    }
    return ok;
}

/* ControllerNode._apply_param: an authenticated ParamCommand, answered with a ParamAck (request 1). */
static void apply_param(const uint8_t *data)
{
    struct flexlink_can_param_command_t f;
    uint8_t result = FLEXLINK_CAN_PARAM_ACK_RESULT_INVALID_CHOICE;
    (void)flexlink_can_param_command_unpack(&f, data, FRAME_BYTES);
    if (param_in_range(f.param_id, f.param_value) != 0) {
        result = FLEXLINK_CAN_PARAM_ACK_RESULT_REFUSED_CHOICE;
        if ((node.state == (uint8_t)FLEXCTL_STATE_INIT) || (node.state == (uint8_t)FLEXCTL_STATE_READY)) {
            flexlink_app_stats.param_not_derivable++; /* the gains are the host tool's (module comment) */
        }
    }
    param_ack(FLEXLINK_CAN_PARAM_ACK_REQUEST_PARAM_COMMAND_CHOICE, f.param_id, f.param_value, result);
}

static void apply_setpoint(const uint8_t *data)
{
    struct flexlink_can_setpoint_t f;
    (void)flexlink_can_setpoint_unpack(&f, data, FRAME_BYTES);
    node.setpoint_counts = f.tip_setpoint_counts;
}

/* ControllerNode._on_auth: hand the secured message the SecOcAuth authenticates to its handler. */
static void on_auth(const uint8_t *data, uint32_t now_us)
{
    struct flexlink_can_sec_oc_auth_t auth;
    secured_t frames;
    int rejected;
    uint32_t stream;
    uint32_t data_id;
    (void)flexlink_can_sec_oc_auth_unpack(&auth, data, FRAME_BYTES);
    switch (auth.secured_message) {
    case 1u: stream = STREAM_MODE; data_id = MODE_ID; break;
    case 2u: stream = STREAM_PARAM; data_id = PARAM_ID; break;
    case 3u: stream = STREAM_SETPOINT; data_id = SETPOINT_ID; break;
    case 4u: stream = STREAM_SENSOR; data_id = SENSOR_ID; break;
    case 5u: /* TorqueCommand and the trip sync: this node's own (nothing waits for them here) */
    case 6u: stream = STREAMS + 1u; data_id = 0u; break;
    default: stream = STREAMS; data_id = 0u; break;
    }
    if (stream == (STREAMS + 1u)) {
        flexlink_app_stats.orphaned++;
    } else if (stream == STREAMS) {
        flexlink_app_stats.unauthenticated++; /* names no secured message */
    } else if (stream == STREAM_SENSOR) {
        on_sensor_auth(&auth, now_us);
    } else if (verify(stream, data_id, &auth, &frames, &rejected) != 0) {
        if (stream == STREAM_MODE) {
            apply_mode(frames.data, now_us);
        } else if (stream == STREAM_PARAM) {
            apply_param(frames.data);
        } else {
            apply_setpoint(frames.data);
        }
    } else {
        /* counted by verify */
    }
}

/* ---- the decoder ------------------------------------------------------------------------------ */

/* The E2E stream of an accepted id, or E2E_STREAMS for a flexlink id this node does not consume. */
static uint32_t e2e_stream_of(uint32_t id)
{
    uint32_t stream;
    switch (id) {
    case MODE_ID: stream = E2E_MODE; break;
    case SETPOINT_ID: stream = E2E_SETPOINT; break;
    case PARAM_ID: stream = E2E_PARAM; break;
    case AUTH_ID: stream = E2E_AUTH; break;
    case SENSOR_ID: stream = E2E_SENSOR; break;
    case STRAIN_ID: stream = E2E_STRAIN; break;
    case PLANT_HEARTBEAT_ID: stream = E2E_PLANT_HEARTBEAT; break;
    default: stream = E2E_STREAMS; break;
    }
    return stream;
}

/* Decoder.decode: 1 when the frame passes (counted), 0 when foreign, ignored or malformed (counted). */
static int decode(uint32_t id, uint8_t dlc, const uint8_t *data, uint32_t *stream)
{
    uint32_t base = id & BASE_ID_MASK;
    flexlink_e2e_status_t status;
    flexlink_app_stats.received++;
    if (((id & HAL_CAN_ID_EXTENDED) != 0u) || (id > 0x7FFu) || ((id & NODE_ID_MASK) != NODE_ID)
        || (base < FIRST_BASE_ID) || (base > LAST_BASE_ID)) {
        flexlink_app_stats.foreign++;
        return 0;
    }
    *stream = e2e_stream_of(id);
    if (*stream == E2E_STREAMS) {
        flexlink_app_stats.ignored++;
        return 0;
    }
    {
        uint32_t lost_before = node.e2e[*stream].lost;
        status = flexlink_e2e_check(&node.e2e[*stream], data, dlc);
        flexlink_app_stats.lost += node.e2e[*stream].lost - lost_before;
    }
    switch (status) {
    case FLEXLINK_E2E_OK: flexlink_app_stats.accepted++; break;
    case FLEXLINK_E2E_WRONG_LENGTH: flexlink_app_stats.wrong_length++; break;
    case FLEXLINK_E2E_BAD_CRC: flexlink_app_stats.bad_crc++; break;
    case FLEXLINK_E2E_REPEATED: flexlink_app_stats.repeated++; break;
    case FLEXLINK_E2E_OUT_OF_ORDER: flexlink_app_stats.out_of_order++; break;
    default: flexlink_app_stats.conflicting++; break;
    }
    return (status == FLEXLINK_E2E_OK) ? 1 : 0;
}

/* ---- the interface ---------------------------------------------------------------------------- */

static void init_checker(uint32_t stream, uint32_t id, uint8_t sequence)
{
    flexlink_e2e_checker_t *c = &node.e2e[stream];
    c->data_id = (uint16_t)id;
    c->max_delta = (uint8_t)E2E_MAX_DELTA;
    c->sequence = sequence;
    c->have_last = 0u;
    c->candidate_run = 0u;
    c->lost = 0u;
}

int flexlink_app_init(void)
{
    static const flexctl_params_t params = FLEXCTL_PARAMS_INIT;            /* flash */
    static const flexctl_weights_t initial_weights = FLEXCTL_WEIGHTS_INIT; /* flash */
    /* cppcheck-suppress unassignedVariable ; zero-initialised (static storage): the state after reset */
    static const node_t fresh_node;
    /* cppcheck-suppress unassignedVariable */
    static const flexlink_app_stats_t fresh_stats;
    int result;
    node = fresh_node;
    flexlink_app_stats = fresh_stats;
    result = flexctl_init(&ctl, &params, &initial_weights);
    /* sequence 0: CRC only, the SecOC freshness value orders these streams */
    init_checker(E2E_MODE, MODE_ID, 0u);
    init_checker(E2E_SETPOINT, SETPOINT_ID, 0u);
    init_checker(E2E_PARAM, PARAM_ID, 0u);
    init_checker(E2E_AUTH, AUTH_ID, 0u);
    init_checker(E2E_SENSOR, SENSOR_ID, 1u);
    init_checker(E2E_STRAIN, STRAIN_ID, 1u);
    init_checker(E2E_PLANT_HEARTBEAT, PLANT_HEARTBEAT_ID, 1u);
    flexlink_app_stats.key_provisioned = (security_init() != 0) ? 1u : 0u;
    if (result != FLEXCTL_OK) {
        flexlink_app_stats.key_provisioned = 0u; /* a configuration this build cannot hold never arms */
    }
    node.state = controller_state();
    flexlink_app_stats.state = node.state;
    node.learning_enabled = params.learning_enabled;
    return result;
}

void flexlink_app_on_frame(uint32_t id, uint8_t dlc, const uint8_t *data, uint32_t now_us)
{
    uint32_t stream = E2E_STREAMS;
    uint32_t conflicting = flexlink_app_stats.conflicting;
    start(now_us);
    if (decode(id, dlc, data, &stream) == 0) {
        /* FlexlinkLink.on_frame: a second sender on the sensor ids is UNTRUSTED */
        if ((flexlink_app_stats.conflicting != conflicting)
            && ((stream == E2E_SENSOR) || (stream == E2E_STRAIN))) {
            flexlink_app_stats.sensor_conflicts++;
            node.have_sensor = 0u;
            sensor_fault();
        }
        return;
    }
    switch (stream) {
    case E2E_SENSOR: on_sensor(data); break;
    case E2E_STRAIN: on_strain(data); break;
    case E2E_PLANT_HEARTBEAT: on_plant_heartbeat(data); break;
    case E2E_AUTH: on_auth(data, now_us); break;
    case E2E_MODE: offer(STREAM_MODE, data, 1u); break;
    case E2E_PARAM: offer(STREAM_PARAM, data, 1u); break;
    default: offer(STREAM_SETPOINT, data, 1u); break;
    }
}

void flexlink_app_on_local_sample(int32_t encoder_counts, const int16_t *strain_adc, int fresh, uint32_t now_us)
{
    uint32_t sample_counter = node.local_sample_counter;
    start(now_us);
    node.local_sample_counter = (node.local_sample_counter + 1u) & 0xFFFFu;
    if (fresh == 0) {
        flexlink_app_stats.sensor_faults++; /* not stepped: the sensor timeout counts on */
        return;
    }
    node.have_last_sensor = 1u;
    node.last_sensor_us = now_us;
    step(encoder_counts, strain_adc, sample_counter);
}

int flexlink_app_poll_due(void)
{
    return (node.auth_due == 0u) ? 1 : 0;
}

void flexlink_app_poll(uint32_t now_us)
{
    uint8_t telemetry[3][FRAME_BYTES];
    uint32_t n;
    start(now_us);
    node.auth_due = 0u;
    n = build_telemetry(telemetry); /* the last step's, before a timeout changes the state */
    send_telemetry(telemetry, n);
    if ((node.state == (uint8_t)FLEXCTL_STATE_RUN) && (node.have_last_sensor != 0u)
        && ((now_us - node.last_sensor_us) >= flexlink_app_config.sensor_timeout_us)) {
        flexctl_sensor_timeout(&ctl);
        flexlink_app_stats.sensor_timeouts++;
        set_state(controller_state());
        send_stop();
    }
    if ((now_us - node.next_heartbeat_us) < 0x80000000u) { /* now >= next on the wrapping clock */
        send_heartbeat(now_us);
    }
}
