/*
 * startup_m4.c - start-up code of the flexlink-M4 image (both board layers): the vector table and
 * Reset_Handler, in C (no assembly file), and main().
 *
 * Vector table (section .isr_vector, placed at 0x08000000 by flexlink-m4.ld): word 0 the initial SP (the
 * top of RAM, _stack_top), word 1 Reset_Handler, the Cortex-M exceptions, then the IRQs of
 * emu_board.h (slot 16 + irq): irq 0 CAN_RX_IRQHandler, irq 1 CONTROL_TIMER_IRQHandler, both defined by
 * the board layer. Reset_Handler copies .data from flash, zeroes .bss, paints the stack region
 * [_stack_bottom, SP) with EMU_STACK_PAINT (the runner's high-water mark reads it), then calls main():
 * board init, application init, the board's interrupts on, then wfi forever.
 *
 * memcpy / memset: the compiler may call them for struct copies and zeroing loops in a build without a
 * C library (-nostdlib); these are the image's only ones.
 */
#include <stddef.h>
#include <stdint.h>

#include "emu_board.h"
#include "flexlink_app.h"
#include "hal.h"

/* flexlink-m4.ld */
extern uint32_t _sidata;
extern uint32_t _sdata;
extern uint32_t _edata;
extern uint32_t _sbss;
extern uint32_t _ebss;
extern uint32_t _stack_bottom;
extern uint32_t _stack_top;

int main(void);
void Reset_Handler(void);
void flexlink_default_handler(void);
void CAN_RX_IRQHandler(void);        /* board layer */
void CONTROL_TIMER_IRQHandler(void); /* board layer */
void *memcpy(void *dst, const void *src, size_t n);
void *memset(void *dst, int c, size_t n);

typedef void (*flexlink_handler_t)(void);
typedef union {
    const uint32_t *stack; /* word 0 */
    flexlink_handler_t handler;
} flexlink_vector_t;

#define VECTORS (EMU_IRQ_VECTOR_BASE + 2u)
extern const flexlink_vector_t flexlink_vector_table[VECTORS];
#define H(f) {.handler = (f)}
#define RESERVED {.handler = (flexlink_handler_t)0}

__attribute__((section(".isr_vector"), used)) const flexlink_vector_t flexlink_vector_table[VECTORS] = {
    {.stack = &_stack_top},        /* 0: initial SP, the top of RAM */
    H(Reset_Handler),              /* 1 */
    H(flexlink_default_handler),   /* 2: NMI */
    H(flexlink_default_handler),   /* 3: HardFault */
    H(flexlink_default_handler),   /* 4: MemManage */
    H(flexlink_default_handler),   /* 5: BusFault */
    H(flexlink_default_handler),   /* 6: UsageFault */
    RESERVED, RESERVED, RESERVED, RESERVED, /* 7..10 */
    H(flexlink_default_handler),   /* 11: SVCall */
    H(flexlink_default_handler),   /* 12: DebugMonitor */
    RESERVED,                      /* 13 */
    H(flexlink_default_handler),   /* 14: PendSV */
    H(flexlink_default_handler),   /* 15: SysTick (unused) */
    H(CAN_RX_IRQHandler),          /* 16 + EMU_IRQ_CAN_RX */
    H(CONTROL_TIMER_IRQHandler),   /* 16 + EMU_IRQ_CONTROL_TIMER */
};

/* Every unused exception: stop here (a debugger or the runner sees the PC in this loop). */
void flexlink_default_handler(void)
{
    for (;;) {
    }
}

void Reset_Handler(void)
{
    const uint32_t *src = &_sidata;
    uint32_t *dst = &_sdata;
    const uint32_t *sp;
    /* the linker's section bounds: one region each, compared as addresses */
    while (dst < &_edata) { /* cppcheck-suppress comparePointers */
        *dst = *src;
        ++dst;
        ++src;
    }
    dst = &_sbss;
    while (dst < &_ebss) { /* cppcheck-suppress comparePointers */
        *dst = 0u;
        ++dst;
    }
    __asm volatile("mov %0, sp" : "=r"(sp));
    dst = &_stack_bottom;
    while (dst < sp) { /* the unused stack below this frame */
        *(volatile uint32_t *)dst = EMU_STACK_PAINT;
        ++dst;
    }
    (void)main();
    for (;;) {
    }
}

int main(void)
{
    hal_init();
    (void)flexlink_app_init(); /* an error leaves the node in INIT, refusing to arm (its heartbeat says INIT) */
    hal_start();
    for (;;) {
        hal_wait_for_interrupt();
    }
}

void *memcpy(void *dst, const void *src, size_t n)
{
    uint8_t *d = (uint8_t *)dst;
    const uint8_t *s = (const uint8_t *)src;
    size_t i;
    for (i = 0u; i < n; ++i) {
        d[i] = s[i];
    }
    return dst;
}

void *memset(void *dst, int c, size_t n)
{
    uint8_t *d = (uint8_t *)dst;
    size_t i;
    for (i = 0u; i < n; ++i) {
        d[i] = (uint8_t)c;
    }
    return dst;
}
