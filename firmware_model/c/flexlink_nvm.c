/* flexlink_nvm.c - the trip counter log in a flash page (see flexlink_nvm.h). */
#include "flexlink_nvm.h"

#define WORD_MASK 0xFFFFFFFFu
#define ERASED_WORD 0xFFFFFFFFu

/* Emulated board (EMU_BOARD.md): the NVM page and its controller's registers. */
#define EMU_NVM_PAGE_ADDR 0x0807F800u
#define EMU_NVM_CTRL_ADDR 0x40022000u
#define EMU_NVM_UNLOCK (*(volatile uint32_t *)(EMU_NVM_CTRL_ADDR + 0x00u))
#define EMU_NVM_ERASE (*(volatile uint32_t *)(EMU_NVM_CTRL_ADDR + 0x04u))
#define EMU_NVM_ADDR (*(volatile uint32_t *)(EMU_NVM_CTRL_ADDR + 0x08u))
#define EMU_NVM_DATA_LO (*(volatile uint32_t *)(EMU_NVM_CTRL_ADDR + 0x0Cu))
#define EMU_NVM_DATA_HI (*(volatile uint32_t *)(EMU_NVM_CTRL_ADDR + 0x10u))
#define EMU_NVM_KEY1 0x45670123u
#define EMU_NVM_KEY2 0xCDEF89ABu

static uint32_t read_word(const volatile uint8_t *page, uint32_t offset)
{
    return (uint32_t)page[offset] | ((uint32_t)page[offset + 1u] << 8) | ((uint32_t)page[offset + 2u] << 16)
           | ((uint32_t)page[offset + 3u] << 24);
}

/* Entry i: 1 and *value when valid, 0 when erased or torn; *used = 0 only when erased. */
static int read_entry(const flexlink_nvm_driver_t *driver, uint32_t i, uint32_t *value, int *used)
{
    const uint32_t offset = i * FLEXLINK_NVM_DOUBLE_WORD_BYTES;
    const uint32_t lo = read_word(driver->page, offset);
    const uint32_t hi = read_word(driver->page, offset + 4u);
    int valid = 0;
    *used = 0;
    if ((lo != ERASED_WORD) || (hi != ERASED_WORD)) {
        *used = 1;
    }
    if ((lo ^ hi) == WORD_MASK) {
        valid = 1;
    }
    *value = lo;
    return valid;
}

int flexlink_nvm_open(flexlink_nvm_counter_t *counter, const flexlink_nvm_driver_t *driver)
{
    uint32_t i;
    int any_valid = 0;
    counter->driver = driver;
    counter->value = 0u;
    counter->next_entry = 0u;
    for (i = 0u; i < FLEXLINK_NVM_ENTRIES; ++i) {
        uint32_t value;
        int used;
        if (read_entry(driver, i, &value, &used) != 0) {
            if ((any_valid == 0) || (value > counter->value)) {
                counter->value = value;
            }
            any_valid = 1;
        }
        if (used != 0) {
            counter->next_entry = i + 1u; /* after the last used entry */
        }
    }
    return (any_valid != 0) ? FLEXLINK_NVM_OK : FLEXLINK_NVM_BLANK;
}

/* Log value in the next erased entry (the erased page's entry 0 when full) and read it back. */
static int store(flexlink_nvm_counter_t *counter, uint32_t value)
{
    const flexlink_nvm_driver_t *driver = counter->driver;
    int status = FLEXLINK_NVM_OK;
    if (counter->next_entry >= FLEXLINK_NVM_ENTRIES) {
        if (driver->erase(driver->ctx) != 0) {
            status = FLEXLINK_NVM_WRITE;
        } else {
            counter->next_entry = 0u;
        }
    }
    if (status == FLEXLINK_NVM_OK) {
        uint32_t read_back = 0u;
        int used = 0;
        const uint32_t entry = counter->next_entry;
        counter->next_entry = entry + 1u; /* a failed program may leave it half written: never programmed again */
        if ((driver->program(driver->ctx, entry * FLEXLINK_NVM_DOUBLE_WORD_BYTES, value, ~value) != 0)
            || (read_entry(driver, entry, &read_back, &used) == 0) || (read_back != value)) {
            status = FLEXLINK_NVM_WRITE;
        } else {
            counter->value = value;
        }
    }
    return status;
}

int flexlink_nvm_advance(flexlink_nvm_counter_t *counter)
{
    int status = FLEXLINK_NVM_EXHAUSTED;
    if (counter->value < FLEXLINK_NVM_TRIP_MAX) {
        status = store(counter, counter->value + 1u);
    }
    return status;
}

int flexlink_nvm_raise_to(flexlink_nvm_counter_t *counter, uint32_t value)
{
    int status = FLEXLINK_NVM_OK;
    if (value > FLEXLINK_NVM_TRIP_MAX) {
        status = FLEXLINK_NVM_RANGE;
    } else if (value > counter->value) {
        status = store(counter, value);
    } else {
        /* not above the counter: nothing to store */
    }
    return status;
}

int flexlink_nvm_commission(const flexlink_nvm_driver_t *driver, uint32_t value)
{
    flexlink_nvm_counter_t counter;
    int status = FLEXLINK_NVM_RANGE;
    if (value <= FLEXLINK_NVM_TRIP_MAX) {
        counter.driver = driver;
        counter.value = 0u;
        counter.next_entry = FLEXLINK_NVM_ENTRIES; /* erase first */
        status = store(&counter, value);
    }
    return status;
}

static int emu_erase(void *ctx)
{
    (void)ctx;
    EMU_NVM_UNLOCK = EMU_NVM_KEY1;
    EMU_NVM_UNLOCK = EMU_NVM_KEY2;
    EMU_NVM_ERASE = 1u;
    return 0;
}

static int emu_program(void *ctx, uint32_t offset, uint32_t lo, uint32_t hi)
{
    (void)ctx;
    EMU_NVM_UNLOCK = EMU_NVM_KEY1;
    EMU_NVM_UNLOCK = EMU_NVM_KEY2;
    EMU_NVM_ADDR = EMU_NVM_PAGE_ADDR + offset;
    EMU_NVM_DATA_LO = lo;
    EMU_NVM_DATA_HI = hi; /* programs the double-word */
    return 0;
}

const flexlink_nvm_driver_t *flexlink_nvm_emu_driver(void)
{
    static const flexlink_nvm_driver_t EMU_DRIVER = {emu_erase, emu_program,
                                                     (const volatile uint8_t *)EMU_NVM_PAGE_ADDR, (void *)0};
    return &EMU_DRIVER;
}
