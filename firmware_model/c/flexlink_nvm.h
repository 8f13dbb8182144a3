/*
 * flexlink_nvm.h - the trip counter in a flash (NVM) page, written as a log of increments (docs/security.md; the
 * C twin of hil/can/freshness_store.py, page images bit-exact with it: tests/firmware_model/test_c_nvm.py).
 *
 * The page (FLEXLINK_NVM_PAGE_BYTES, erased to 0xFF, programmed one 8-byte double-word at a time, only an erased
 * double-word can be programmed) holds FLEXLINK_NVM_ENTRIES entries: entry = value (low word) and its
 * complement (high word). The counter is the largest valid entry; an increment programs the next erased entry
 * and reads it back before the value is used; only a full page is erased (one erase per 256 increments). A torn
 * entry (power lost while programming) fails its complement check: skipped, never reused. A page without a
 * valid entry is unprovisioned or lost (power lost between the erase of a full page and its first program):
 * flexlink_nvm_open says so (FLEXLINK_NVM_BLANK) and the application refuses to arm, as for a missing key.
 *
 * The flash controller is behind flexlink_nvm_driver_t (function pointers and a memory-mapped read pointer):
 * the emulated board's NVM controller (EMU_BOARD.md) in flexlink_nvm_emu_driver(), a RAM page in the host tests.
 * No allocation, no floating point, no .data/.bss.
 */
#ifndef FLEXLINK_NVM_H
#define FLEXLINK_NVM_H

#include <stdint.h>

#define FLEXLINK_NVM_PAGE_BYTES 2048u
#define FLEXLINK_NVM_DOUBLE_WORD_BYTES 8u
#define FLEXLINK_NVM_ENTRIES (FLEXLINK_NVM_PAGE_BYTES / FLEXLINK_NVM_DOUBLE_WORD_BYTES)
#define FLEXLINK_NVM_TRIP_MAX 0xFFFFu /* the trip travels whole in the sync's 16-bit freshness signal */

#define FLEXLINK_NVM_OK 0
#define FLEXLINK_NVM_BLANK 1     /* no valid entry: unprovisioned, or the count was lost */
#define FLEXLINK_NVM_EXHAUSTED 2 /* the counter is at its maximum: a new key is needed */
#define FLEXLINK_NVM_WRITE 3     /* the driver failed, or an entry did not read back */
#define FLEXLINK_NVM_RANGE 4     /* a value outside 0..FLEXLINK_NVM_TRIP_MAX */

typedef struct {
    /* Erase the page to 0xFF; 0 on success. */
    int (*erase)(void *ctx);
    /* Program the erased double-word at byte offset (8-byte aligned) with low word lo and high word hi; 0 on success. */
    int (*program)(void *ctx, uint32_t offset, uint32_t lo, uint32_t hi);
    const volatile uint8_t *page; /* the page, memory-mapped for reading */
    void *ctx;
} flexlink_nvm_driver_t;

typedef struct {
    const flexlink_nvm_driver_t *driver;
    uint32_t value;      /* the counter */
    uint32_t next_entry; /* the next erased entry; FLEXLINK_NVM_ENTRIES when the page is full */
} flexlink_nvm_counter_t;

/* Read the counter from the page (the largest valid entry): FLEXLINK_NVM_OK or FLEXLINK_NVM_BLANK. */
int flexlink_nvm_open(flexlink_nvm_counter_t *counter, const flexlink_nvm_driver_t *driver);

/* Add one, stored and read back before it returns (counter->value is then the new trip); an error code otherwise
 * (value unchanged). */
int flexlink_nvm_advance(flexlink_nvm_counter_t *counter);

/* Store value when it is above the counter (a follower's last trip seen); FLEXLINK_NVM_OK also when not above. */
int flexlink_nvm_raise_to(flexlink_nvm_counter_t *counter, uint32_t value);

/* Commissioning: erase the page and write entry 0 = value. */
int flexlink_nvm_commission(const flexlink_nvm_driver_t *driver, uint32_t value);

/* The emulated board's NVM controller (EMU_BOARD.md: page at 0x0807F800, controller at 0x40022000). */
const flexlink_nvm_driver_t *flexlink_nvm_emu_driver(void);

#endif /* FLEXLINK_NVM_H */
