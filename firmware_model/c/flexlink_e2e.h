/*
 * flexlink_e2e.h - end-to-end protection of flexlink CAN frames (docs/protocol.md, "End-to-end
 * protection"; the C twin of hil/can/e2e.py, checked against it on shared frames by
 * tests/firmware_model/test_c_e2e.py).
 *
 * CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF, not reflected) in byte 0 over the data id
 * (the frame's arbitration id, node id included: low byte, high byte) and bytes 1..7; a 4-bit
 * rolling counter in the low nibble of byte 1. No floating point, no allocation.
 */
#ifndef FLEXLINK_E2E_H
#define FLEXLINK_E2E_H

#include <stdint.h>

#define FLEXLINK_E2E_FRAME_LENGTH 8u
#define FLEXLINK_E2E_COUNTER_MODULUS 16u

typedef enum {
    FLEXLINK_E2E_OK = 0,
    FLEXLINK_E2E_WRONG_LENGTH = 1,
    FLEXLINK_E2E_BAD_CRC = 2,
    FLEXLINK_E2E_REPEATED = 3,
    FLEXLINK_E2E_OUT_OF_ORDER = 4,
    FLEXLINK_E2E_CONFLICTING = 5
} flexlink_e2e_status_t;

/* Consecutive frames, the first of them out of order, after which the checker follows them. */
#define FLEXLINK_E2E_RESYNC_FRAMES 2u

/* The receiver state of one stream (one arbitration id). Zero-initialise, then set data_id,
 * max_delta and sequence (1: check the rolling counter; 0: length and CRC only, for the streams
 * whose order is the SecOC freshness value: ModeCommand, ParamCommand, Setpoint, SecOcAuth). */
typedef struct {
    uint16_t data_id;   /* the sender's data id: the frame's arbitration id */
    uint8_t max_delta;  /* largest counter step still OK, 1..7 (the Python default is 3) */
    uint8_t sequence;   /* 1: rolling counter checked */
    uint8_t have_last;  /* 0 until the first frame in sequence */
    uint8_t last_counter;
    uint8_t candidate_counter; /* last out-of-order counter */
    uint8_t candidate_run;     /* consecutive out-of-order frames ending at candidate_counter (0: none) */
    uint8_t last_data[FLEXLINK_E2E_FRAME_LENGTH]; /* the last frame in sequence (repeated vs conflicting) */
    uint32_t lost;      /* frames skipped by OK steps */
} flexlink_e2e_checker_t;

/* CRC-8 SAE J1850 of len bytes; "123456789" gives 0x4B. */
uint8_t flexlink_e2e_crc8(const uint8_t *data, uint32_t len);

/* The E2E CRC of an 8-byte frame: over data_id (LE) and frame[1..7]. */
uint8_t flexlink_e2e_frame_crc(uint16_t data_id, const uint8_t frame[FLEXLINK_E2E_FRAME_LENGTH]);

/* Put counter (0..15) into the low nibble of frame[1] and the CRC into frame[0]. */
void flexlink_e2e_protect(uint16_t data_id, uint8_t frame[FLEXLINK_E2E_FRAME_LENGTH], uint8_t counter);

/* Classify one received frame, in the order of hil/can/e2e.py (length, CRC, counter; a delta of 0
 * with other bytes is CONFLICTING, one out-of-order frame never moves the sequence); the age check
 * (stale) is the caller's, who owns the clock. */
flexlink_e2e_status_t flexlink_e2e_check(flexlink_e2e_checker_t *checker, const uint8_t *frame, uint32_t len);

#endif /* FLEXLINK_E2E_H */
