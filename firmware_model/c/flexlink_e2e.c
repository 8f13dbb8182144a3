/* flexlink_e2e.c - CRC-8 SAE J1850 and the rolling counter of flexlink frames (see flexlink_e2e.h). */
#include "flexlink_e2e.h"

#define CRC8_POLY 0x1Du
#define CRC8_INIT 0xFFu
#define CRC8_XOROUT 0xFFu

static uint8_t crc8_update(uint8_t crc, uint8_t byte)
{
    uint8_t value = (uint8_t)(crc ^ byte);
    uint32_t bit;
    for (bit = 0u; bit < 8u; ++bit) {
        if ((value & 0x80u) != 0u) {
            value = (uint8_t)((uint8_t)(value << 1) ^ CRC8_POLY);
        } else {
            value = (uint8_t)(value << 1);
        }
    }
    return value;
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
