/*
 * board_emu.c - the hal.h functions both emulated boards share: EMUCAN (classic CAN, RX FIFO of 32, 3 TX
 * mailboxes), the TIMEBASE microsecond counter, the key page, wfi. A vendor HAL replaces exactly these
 * (PORTING.md): e.g. STM32G4 FDCAN in classic mode, TIM2 at 1 MHz, a flash page outside the image.
 */
#include <stdint.h>

#include "board_emu.h"
#include "flexctl_crc.h"
#include "flexlink_app.h"
#include "hal.h"

uint32_t hal_now_us(void)
{
    return EMU_REG(EMU_TIMEBASE_BASE, EMU_TIMEBASE_NOW_US);
}

int hal_can_receive(uint32_t *id, uint8_t *dlc, uint8_t data[HAL_CAN_MAX_DLC])
{
    uint32_t lo;
    uint32_t hi;
    uint32_t n;
    if (EMU_REG(EMU_CAN_BASE, EMU_CAN_RX_COUNT) == 0u) {
        return 0;
    }
    *id = EMU_REG(EMU_CAN_BASE, EMU_CAN_RX_ID);
    n = EMU_REG(EMU_CAN_BASE, EMU_CAN_RX_DLC);
    lo = EMU_REG(EMU_CAN_BASE, EMU_CAN_RX_DATA0);
    hi = EMU_REG(EMU_CAN_BASE, EMU_CAN_RX_DATA1);
    EMU_REG(EMU_CAN_BASE, EMU_CAN_RX_POP) = 1u;
    *dlc = (uint8_t)((n > HAL_CAN_MAX_DLC) ? HAL_CAN_MAX_DLC : n);
    /* byte by byte without a loop: GCC merges each four into one (unaligned) word store on the M4 */
    data[0] = (uint8_t)lo;
    data[1] = (uint8_t)(lo >> 8);
    data[2] = (uint8_t)(lo >> 16);
    data[3] = (uint8_t)(lo >> 24);
    data[4] = (uint8_t)hi;
    data[5] = (uint8_t)(hi >> 8);
    data[6] = (uint8_t)(hi >> 16);
    data[7] = (uint8_t)(hi >> 24);
    return 1;
}

int hal_can_send(uint32_t id, const uint8_t data[HAL_CAN_MAX_DLC])
{
    uint32_t lo;
    uint32_t hi;
    if (EMU_REG(EMU_CAN_BASE, EMU_CAN_TX_FREE) == 0u) {
        return 0;
    }
    /* the payload's two little-endian words, written out (no loop): one (unaligned) word load each on the M4,
     * about 40 cycles a frame less than the byte loop */
    lo = (uint32_t)data[0] | ((uint32_t)data[1] << 8) | ((uint32_t)data[2] << 16) | ((uint32_t)data[3] << 24);
    hi = (uint32_t)data[4] | ((uint32_t)data[5] << 8) | ((uint32_t)data[6] << 16) | ((uint32_t)data[7] << 24);
    EMU_REG(EMU_CAN_BASE, EMU_CAN_TX_ID) = id;
    EMU_REG(EMU_CAN_BASE, EMU_CAN_TX_DLC) = HAL_CAN_MAX_DLC;
    EMU_REG(EMU_CAN_BASE, EMU_CAN_TX_DATA0) = lo;
    EMU_REG(EMU_CAN_BASE, EMU_CAN_TX_DATA1) = hi;
    EMU_REG(EMU_CAN_BASE, EMU_CAN_TX_SEND) = 1u;
    return 1;
}

const flexlink_nvm_driver_t *hal_nvm_driver(void)
{
    return flexlink_nvm_emu_driver(); /* the page at 0x0807F800 through the NVM controller (EMU_BOARD.md) */
}

int hal_secoc_key(uint8_t key[16])
{
    const volatile uint8_t *page = (const volatile uint8_t *)EMU_KEY_PAGE;
    uint32_t i;
    int provisioned = 0;
    for (i = 0u; i < EMU_KEY_SIZE; ++i) {
        key[i] = page[i];
        if (key[i] != 0xFFu) {
            provisioned = 1;
        }
    }
    return provisioned;
}

#ifdef FLEXCTL_HAL_CRC32_EXTERNAL
/* The weight CRC on the CRC unit (flexctl_crc.h; the CRC-unit build): words loaded into DR, unrolled by four
 * so the unit's 4 cycles per word set the pace (as emu_harness.c's, which the cycle figures of the step use). */
uint32_t flexctl_hal_crc32(uint32_t crc, const uint32_t *data, uint32_t words)
{
    uint32_t i = 0u;
    EMU_REG(EMU_CRC_BASE, EMU_CRC_REG_INIT) = crc;
    EMU_REG(EMU_CRC_BASE, EMU_CRC_REG_CR) = 1u;
    while ((i + 4u) <= words) {
        EMU_REG(EMU_CRC_BASE, EMU_CRC_REG_DR) = data[i];
        EMU_REG(EMU_CRC_BASE, EMU_CRC_REG_DR) = data[i + 1u];
        EMU_REG(EMU_CRC_BASE, EMU_CRC_REG_DR) = data[i + 2u];
        EMU_REG(EMU_CRC_BASE, EMU_CRC_REG_DR) = data[i + 3u];
        i += 4u;
    }
    while (i < words) {
        EMU_REG(EMU_CRC_BASE, EMU_CRC_REG_DR) = data[i];
        ++i;
    }
    return EMU_REG(EMU_CRC_BASE, EMU_CRC_REG_DR);
}
#endif

void hal_wait_for_interrupt(void)
{
    __asm volatile("wfi");
}

void hal_emu_receive_all(uint32_t now_us)
{
    uint32_t id;
    uint8_t dlc;
    uint8_t data[HAL_CAN_MAX_DLC];
    while (hal_can_receive(&id, &dlc, data) != 0) {
        flexlink_app_on_frame(id, dlc, data, now_us);
    }
}
