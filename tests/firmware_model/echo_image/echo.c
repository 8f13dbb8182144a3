/* A tiny image for the runner's tests: the board contract (EMU_BOARD.md) without the controller.
 * CAN_RX: every frame is sent back with id + 1 and its bytes inverted; a frame with id 0x7F0 also
 * programs its 8 bytes into the NVM page at offset 8 * data[0] (erasing first when data[1] == 1);
 * id 0x7F1 is answered with the key page's first 8 bytes; id 0x7F2 recurses data[0] levels deep
 * (stack high-water mark). irq 1 (the HIL board's idle tick): sends id 0x100 with NOW_US. irq 2 (this
 * test image only, on the drive board): sends id 0x200 with the encoder count and ADC channel 0, and
 * writes TORQUE_Q15 = ADC0. */
#include <stdint.h>
#include "../../../firmware_model/c/board/emu_board.h"

#define REG(base, off) (*(volatile uint32_t *)((base) + (off)))

extern uint32_t _etext, _sdata, _edata, _sbss, _ebss, _stack_bottom, _stack_top;
void Reset_Handler(void);
void CAN_RX_IRQHandler(void);
void TICK_IRQHandler(void);
void DRIVE_IRQHandler(void);
void hal_wait_for_interrupt(void);
int main(void);

__attribute__((section(".isr_vector"), used)) static void (*const vectors[16 + 8])(void) = {
    (void (*)(void))&_stack_top, Reset_Handler,
    [16 + 0] = CAN_RX_IRQHandler, [16 + 1] = TICK_IRQHandler, [16 + 2] = DRIVE_IRQHandler,
};

static uint32_t frames_seen = 7u; /* .data: copied by Reset_Handler */
static uint32_t ticks;             /* .bss */

static void send(uint32_t id, uint32_t dlc, uint32_t lo, uint32_t hi)
{
    if (REG(EMU_CAN_BASE, EMU_CAN_TX_FREE) == 0u) { return; }
    REG(EMU_CAN_BASE, EMU_CAN_TX_ID) = id;
    REG(EMU_CAN_BASE, EMU_CAN_TX_DLC) = dlc;
    REG(EMU_CAN_BASE, EMU_CAN_TX_DATA0) = lo;
    REG(EMU_CAN_BASE, EMU_CAN_TX_DATA1) = hi;
    REG(EMU_CAN_BASE, EMU_CAN_TX_SEND) = 1u;
}

__attribute__((noipa)) static uint32_t deep(uint32_t n)
{
    volatile uint32_t pad[8];
    pad[0] = n;
    return n == 0u ? 0u : deep(n - 1u) + pad[0];
}

static void nvm_program(uint32_t slot, uint32_t erase, uint32_t lo, uint32_t hi)
{
    REG(EMU_NVM_CTRL_BASE, EMU_NVM_UNLOCK) = EMU_NVM_KEY1;
    REG(EMU_NVM_CTRL_BASE, EMU_NVM_UNLOCK) = EMU_NVM_KEY2;
    if (erase != 0u) { REG(EMU_NVM_CTRL_BASE, EMU_NVM_ERASE) = 1u; }
    REG(EMU_NVM_CTRL_BASE, EMU_NVM_ADDR) = EMU_NVM_PAGE + 8u * slot;
    REG(EMU_NVM_CTRL_BASE, EMU_NVM_DATA_LO) = lo;
    REG(EMU_NVM_CTRL_BASE, EMU_NVM_DATA_HI) = hi;
}

void CAN_RX_IRQHandler(void)
{
    while (REG(EMU_CAN_BASE, EMU_CAN_RX_COUNT) != 0u) {
        uint32_t id = REG(EMU_CAN_BASE, EMU_CAN_RX_ID);
        uint32_t dlc = REG(EMU_CAN_BASE, EMU_CAN_RX_DLC);
        uint32_t lo = REG(EMU_CAN_BASE, EMU_CAN_RX_DATA0);
        uint32_t hi = REG(EMU_CAN_BASE, EMU_CAN_RX_DATA1);
        REG(EMU_CAN_BASE, EMU_CAN_RX_POP) = 1u;
        frames_seen++;
        if (id == 0x7F0u) {
            nvm_program(lo & 0xFFu, (lo >> 8) & 0xFFu, lo, hi);
        } else if (id == 0x7F1u) {
            const volatile uint32_t *key = (const volatile uint32_t *)EMU_KEY_PAGE;
            send(0x7F9u, 8u, key[0], key[1]);
        } else if (id == 0x7F2u) {
            send(0x7FAu, 4u, deep(lo & 0xFFu), 0u);
        } else {
            send((id & EMU_CAN_ID_EXTENDED) | ((id & 0x1FFFFFFFu) + 1u), dlc, ~lo, ~hi);
        }
    }
}

void TICK_IRQHandler(void)
{
    ticks++;
    send(0x100u, 8u, REG(EMU_TIMEBASE_BASE, EMU_TIMEBASE_NOW_US), ticks);
}

void DRIVE_IRQHandler(void)
{
    uint32_t adc0 = REG(EMU_ADC_BASE, EMU_ADC_DATA0);
    REG(EMU_ADC_BASE, EMU_ADC_TORQUE_Q15) = adc0;
    send(0x200u, 8u, REG(EMU_ENCODER_BASE, EMU_ENCODER_CNT), (adc0 & 0xFFFFu) | (REG(EMU_ADC_BASE, EMU_ADC_READY) << 16));
}

__attribute__((noinline)) void hal_wait_for_interrupt(void)
{
    __asm volatile("wfi");
}

void Reset_Handler(void)
{
    uint32_t *src = &_etext;
    for (uint32_t *dst = &_sdata; dst < &_edata; dst++) { *dst = *src++; }
    for (uint32_t *dst = &_sbss; dst < &_ebss; dst++) { *dst = 0u; }
    uint32_t *sp;
    __asm volatile("mov %0, sp" : "=r"(sp));
    for (uint32_t *p = &_stack_bottom; p < sp - 8; p++) { *p = EMU_STACK_PAINT; }
    (void)main();
}

int main(void)
{
    send(0x7FFu, 4u, frames_seen, 0u); /* boot message: 7 from .data */
    for (;;) { hal_wait_for_interrupt(); }
}
