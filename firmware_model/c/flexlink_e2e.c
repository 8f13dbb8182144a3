/* flexlink_e2e.c - CRC-8 SAE J1850 and the rolling counter of flexlink frames (see flexlink_e2e.h). */
#include "flexlink_e2e.h"

#define CRC8_INIT 0xFFu
#define CRC8_XOROUT 0xFFu

/* The CRC-8 (poly 0x1D, not reflected) of every byte value: one lookup per byte instead of eight shifts
 * (the receive and send path of every frame; hil/can/e2e.py _build_crc8_table, checked against it by
 * tests/firmware_model/test_c_e2e.py through every protected message). 256 bytes of flash. */
static uint8_t crc8_update(uint8_t crc, uint8_t byte)
{
    static const uint8_t crc8_table[256] = {
        0x00u, 0x1Du, 0x3Au, 0x27u, 0x74u, 0x69u, 0x4Eu, 0x53u, 0xE8u, 0xF5u, 0xD2u, 0xCFu, 0x9Cu, 0x81u, 0xA6u, 0xBBu,
        0xCDu, 0xD0u, 0xF7u, 0xEAu, 0xB9u, 0xA4u, 0x83u, 0x9Eu, 0x25u, 0x38u, 0x1Fu, 0x02u, 0x51u, 0x4Cu, 0x6Bu, 0x76u,
        0x87u, 0x9Au, 0xBDu, 0xA0u, 0xF3u, 0xEEu, 0xC9u, 0xD4u, 0x6Fu, 0x72u, 0x55u, 0x48u, 0x1Bu, 0x06u, 0x21u, 0x3Cu,
        0x4Au, 0x57u, 0x70u, 0x6Du, 0x3Eu, 0x23u, 0x04u, 0x19u, 0xA2u, 0xBFu, 0x98u, 0x85u, 0xD6u, 0xCBu, 0xECu, 0xF1u,
        0x13u, 0x0Eu, 0x29u, 0x34u, 0x67u, 0x7Au, 0x5Du, 0x40u, 0xFBu, 0xE6u, 0xC1u, 0xDCu, 0x8Fu, 0x92u, 0xB5u, 0xA8u,
        0xDEu, 0xC3u, 0xE4u, 0xF9u, 0xAAu, 0xB7u, 0x90u, 0x8Du, 0x36u, 0x2Bu, 0x0Cu, 0x11u, 0x42u, 0x5Fu, 0x78u, 0x65u,
        0x94u, 0x89u, 0xAEu, 0xB3u, 0xE0u, 0xFDu, 0xDAu, 0xC7u, 0x7Cu, 0x61u, 0x46u, 0x5Bu, 0x08u, 0x15u, 0x32u, 0x2Fu,
        0x59u, 0x44u, 0x63u, 0x7Eu, 0x2Du, 0x30u, 0x17u, 0x0Au, 0xB1u, 0xACu, 0x8Bu, 0x96u, 0xC5u, 0xD8u, 0xFFu, 0xE2u,
        0x26u, 0x3Bu, 0x1Cu, 0x01u, 0x52u, 0x4Fu, 0x68u, 0x75u, 0xCEu, 0xD3u, 0xF4u, 0xE9u, 0xBAu, 0xA7u, 0x80u, 0x9Du,
        0xEBu, 0xF6u, 0xD1u, 0xCCu, 0x9Fu, 0x82u, 0xA5u, 0xB8u, 0x03u, 0x1Eu, 0x39u, 0x24u, 0x77u, 0x6Au, 0x4Du, 0x50u,
        0xA1u, 0xBCu, 0x9Bu, 0x86u, 0xD5u, 0xC8u, 0xEFu, 0xF2u, 0x49u, 0x54u, 0x73u, 0x6Eu, 0x3Du, 0x20u, 0x07u, 0x1Au,
        0x6Cu, 0x71u, 0x56u, 0x4Bu, 0x18u, 0x05u, 0x22u, 0x3Fu, 0x84u, 0x99u, 0xBEu, 0xA3u, 0xF0u, 0xEDu, 0xCAu, 0xD7u,
        0x35u, 0x28u, 0x0Fu, 0x12u, 0x41u, 0x5Cu, 0x7Bu, 0x66u, 0xDDu, 0xC0u, 0xE7u, 0xFAu, 0xA9u, 0xB4u, 0x93u, 0x8Eu,
        0xF8u, 0xE5u, 0xC2u, 0xDFu, 0x8Cu, 0x91u, 0xB6u, 0xABu, 0x10u, 0x0Du, 0x2Au, 0x37u, 0x64u, 0x79u, 0x5Eu, 0x43u,
        0xB2u, 0xAFu, 0x88u, 0x95u, 0xC6u, 0xDBu, 0xFCu, 0xE1u, 0x5Au, 0x47u, 0x60u, 0x7Du, 0x2Eu, 0x33u, 0x14u, 0x09u,
        0x7Fu, 0x62u, 0x45u, 0x58u, 0x0Bu, 0x16u, 0x31u, 0x2Cu, 0x97u, 0x8Au, 0xADu, 0xB0u, 0xE3u, 0xFEu, 0xD9u, 0xC4u,
    };
    return crc8_table[(uint8_t)(crc ^ byte)];
}

uint8_t flexlink_e2e_crc8(const uint8_t *data, uint32_t len)
{
    uint8_t crc = CRC8_INIT;
    uint32_t i;
    for (i = 0u; i < len; ++i) {
        crc = crc8_update(crc, data[i]);
    }
    return (uint8_t)(crc ^ CRC8_XOROUT);
}

uint8_t flexlink_e2e_frame_crc(uint16_t data_id, const uint8_t frame[FLEXLINK_E2E_FRAME_LENGTH])
{
    uint8_t crc = CRC8_INIT;
    uint32_t i;
    crc = crc8_update(crc, (uint8_t)(data_id & 0xFFu));
    crc = crc8_update(crc, (uint8_t)(data_id >> 8));
    for (i = 1u; i < FLEXLINK_E2E_FRAME_LENGTH; ++i) {
        crc = crc8_update(crc, frame[i]);
    }
    return (uint8_t)(crc ^ CRC8_XOROUT);
}

void flexlink_e2e_protect(uint16_t data_id, uint8_t frame[FLEXLINK_E2E_FRAME_LENGTH], uint8_t counter)
{
    frame[1] = (uint8_t)((frame[1] & 0xF0u) | (counter & 0x0Fu));
    frame[0] = flexlink_e2e_frame_crc(data_id, frame);
}

static int same_frame(const uint8_t *a, const uint8_t *b)
{
    uint32_t i;
    for (i = 0u; i < FLEXLINK_E2E_FRAME_LENGTH; ++i) {
        if (a[i] != b[i]) {
            return 0;
        }
    }
    return 1;
}

/* Note an out-of-order counter; nonzero once FLEXLINK_E2E_RESYNC_FRAMES of them follow each other. */
static int follows_candidate(flexlink_e2e_checker_t *checker, uint8_t counter)
{
    uint8_t step = (uint8_t)((uint8_t)(counter - checker->candidate_counter) & 0x0Fu);
    uint8_t run = 1u;
    if ((checker->candidate_run != 0u) && (step >= 1u) && (step <= checker->max_delta)) {
        run = (uint8_t)(checker->candidate_run + 1u);
    }
    checker->candidate_counter = counter;
    checker->candidate_run = run;
    return (run >= FLEXLINK_E2E_RESYNC_FRAMES) ? 1 : 0;
}

flexlink_e2e_status_t flexlink_e2e_check(flexlink_e2e_checker_t *checker, const uint8_t *frame, uint32_t len)
{
    uint8_t counter;
    uint8_t delta;
    uint32_t i;
    if (len != FLEXLINK_E2E_FRAME_LENGTH) {
        return FLEXLINK_E2E_WRONG_LENGTH;
    }
    if (frame[0] != flexlink_e2e_frame_crc(checker->data_id, frame)) {
        return FLEXLINK_E2E_BAD_CRC;
    }
    if (checker->sequence == 0u) {
        return FLEXLINK_E2E_OK;
    }
    counter = (uint8_t)(frame[1] & 0x0Fu);
    delta = 1u;
    if (checker->have_last != 0u) {
        delta = (uint8_t)((uint8_t)(counter - checker->last_counter) & 0x0Fu);
    }
    if (delta == 0u) {
        return (same_frame(frame, checker->last_data) != 0) ? FLEXLINK_E2E_REPEATED : FLEXLINK_E2E_CONFLICTING;
    }
    if ((delta > checker->max_delta) && (follows_candidate(checker, counter) == 0)) {
        return FLEXLINK_E2E_OUT_OF_ORDER;
    }
    checker->candidate_run = 0u;
    checker->have_last = 1u;
    checker->last_counter = counter;
    for (i = 0u; i < FLEXLINK_E2E_FRAME_LENGTH; ++i) {
        checker->last_data[i] = frame[i];
    }
    if (delta <= checker->max_delta) {
        checker->lost += (uint32_t)delta - 1u;
    }
    return FLEXLINK_E2E_OK;
}
