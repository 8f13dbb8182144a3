/*
 * board_host.c - the host-test board: the application (flexlink_app.c) built with the host gcc into a
 * shared library and driven frame by frame from Python (firmware_model/app_host.py, tests/firmware_model/
 * test_flexlink_app.py). The clock is what the caller passes, the key what it sets, the sent frames are
 * collected in a buffer the caller reads and clears; the torque of the current loop is kept.
 */
#include <stdint.h>

#include "flexlink_app.h"
#include "hal.h"

#define HOST_TX_FRAMES 64u

static uint32_t host_now_us;
static uint8_t host_key[16];
static int host_key_provisioned;
static uint32_t host_tx_count;
static uint32_t host_tx_dropped;
static uint32_t host_tx_id[HOST_TX_FRAMES];
static uint8_t host_tx_data[HOST_TX_FRAMES][HAL_CAN_MAX_DLC];
static int16_t host_torque_q15;
static uint8_t *host_nvm_page; /* the caller's 2 KiB RAM page (NULL: no NVM, trip 0) */
static flexlink_nvm_driver_t host_nvm;
static uint32_t host_nvm_erases;

void flexlink_host_set_key(const uint8_t key[16], int provisioned);
void flexlink_host_set_nvm(uint8_t *page);
uint32_t flexlink_host_nvm_erases(void);
int flexlink_host_init(uint32_t sensor_timeout_us);
void flexlink_host_frame(uint32_t id, uint8_t dlc, const uint8_t *data, uint32_t now_us);
void flexlink_host_local_sample(int32_t encoder_counts, const int16_t *strain_adc, int fresh, uint32_t now_us);
void flexlink_host_poll(uint32_t now_us);
int flexlink_host_poll_due(void);
uint32_t flexlink_host_tx_count(void);
uint32_t flexlink_host_tx_get(uint32_t index, uint8_t data[HAL_CAN_MAX_DLC]);
void flexlink_host_tx_clear(void);
int16_t flexlink_host_torque_q15(void);

void hal_init(void) {}
void hal_start(void) {}
void hal_wait_for_interrupt(void) {}

uint32_t hal_now_us(void)
{
    return host_now_us;
}

int hal_can_receive(uint32_t *id, uint8_t *dlc, uint8_t data[HAL_CAN_MAX_DLC])
{
    (void)id;
    (void)dlc;
    (void)data;
    return 0; /* the caller hands frames in with flexlink_host_frame */
}

int hal_can_send(uint32_t id, const uint8_t data[HAL_CAN_MAX_DLC])
{
    uint32_t i;
    if (host_tx_count >= HOST_TX_FRAMES) {
        host_tx_dropped++;
        return 0;
    }
    host_tx_id[host_tx_count] = id;
    for (i = 0u; i < HAL_CAN_MAX_DLC; ++i) {
        host_tx_data[host_tx_count][i] = data[i];
    }
    host_tx_count++;
    return 1;
}

void hal_set_torque_q15(int16_t torque_q15)
{
    host_torque_q15 = torque_q15;
}

int hal_secoc_key(uint8_t key[16])
{
    uint32_t i;
    for (i = 0u; i < 16u; ++i) {
        key[i] = host_key[i];
    }
    return host_key_provisioned;
}

/* The RAM page with the flash rules (erase to 0xFF, program only an erased double-word). */
static int host_nvm_erase(void *ctx)
{
    uint32_t i;
    (void)ctx;
    for (i = 0u; i < FLEXLINK_NVM_PAGE_BYTES; ++i) {
        host_nvm_page[i] = 0xFFu;
    }
    host_nvm_erases++;
    return 0;
}

static int host_nvm_program(void *ctx, uint32_t offset, uint32_t lo, uint32_t hi)
{
    uint32_t i;
    (void)ctx;
    for (i = 0u; i < FLEXLINK_NVM_DOUBLE_WORD_BYTES; ++i) {
        if (host_nvm_page[offset + i] != 0xFFu) {
            return 1;
        }
    }
    for (i = 0u; i < 4u; ++i) {
        host_nvm_page[offset + i] = (uint8_t)(lo >> (8u * i));
        host_nvm_page[offset + 4u + i] = (uint8_t)(hi >> (8u * i));
    }
    return 0;
}

const flexlink_nvm_driver_t *hal_nvm_driver(void)
{
    return (host_nvm_page == (uint8_t *)0) ? (const flexlink_nvm_driver_t *)0 : &host_nvm;
}

void flexlink_host_set_nvm(uint8_t *page)
{
    host_nvm_page = page;
    host_nvm.erase = host_nvm_erase;
    host_nvm.program = host_nvm_program;
    host_nvm.page = page;
    host_nvm.ctx = (void *)0;
}

uint32_t flexlink_host_nvm_erases(void)
{
    return host_nvm_erases;
}

void flexlink_host_set_key(const uint8_t key[16], int provisioned)
{
    uint32_t i;
    for (i = 0u; i < 16u; ++i) {
        host_key[i] = key[i];
    }
    host_key_provisioned = provisioned;
}

int flexlink_host_init(uint32_t sensor_timeout_us)
{
    int result;
    host_tx_count = 0u;
    host_torque_q15 = 0;
    result = flexlink_app_init();
    flexlink_app_config.sensor_timeout_us = sensor_timeout_us;
    return result;
}

void flexlink_host_frame(uint32_t id, uint8_t dlc, const uint8_t *data, uint32_t now_us)
{
    host_now_us = now_us;
    flexlink_app_on_frame(id, dlc, data, now_us);
}

void flexlink_host_local_sample(int32_t encoder_counts, const int16_t *strain_adc, int fresh, uint32_t now_us)
{
    host_now_us = now_us;
    flexlink_app_on_local_sample(encoder_counts, strain_adc, fresh, now_us);
}

void flexlink_host_poll(uint32_t now_us)
{
    host_now_us = now_us;
    flexlink_app_poll(now_us);
}

int flexlink_host_poll_due(void)
{
    return flexlink_app_poll_due();
}

uint32_t flexlink_host_tx_count(void)
{
    return host_tx_count;
}

/* The id of sent frame index (its 8 bytes into data); 0 for an index not sent. */
uint32_t flexlink_host_tx_get(uint32_t index, uint8_t data[HAL_CAN_MAX_DLC])
{
    uint32_t i;
    if (index >= host_tx_count) {
        return 0u;
    }
    for (i = 0u; i < HAL_CAN_MAX_DLC; ++i) {
        data[i] = host_tx_data[index][i];
    }
    return host_tx_id[index];
}

void flexlink_host_tx_clear(void)
{
    host_tx_count = 0u;
}

int16_t flexlink_host_torque_q15(void)
{
    return host_torque_q15;
}
