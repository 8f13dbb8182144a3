/*
 * flexctl_crc.c - the software default of flexctl_hal_crc32 (flexctl_crc.h). A board support
 * package with a CRC peripheral compiles with -DFLEXCTL_HAL_CRC32_EXTERNAL and links its own
 * definition instead (docs/firmware-cost.md has an STM32 one).
 */
#include "flexctl_crc.h"

#include "tables.h"

#ifndef FLEXCTL_HAL_CRC32_EXTERNAL
#if !defined(__ARM_ARCH_6M__)
/* The four slicing-by-4 tables (tables.c flexctl_crc32_table), one pointer each: one base register per table. */
typedef struct {
    const uint32_t *t0;
    const uint32_t *t1;
    const uint32_t *t2;
    const uint32_t *t3;
} crc32_tables_t;

/* One word: four independent lookups, the indices formed before the loads. */
static inline uint32_t crc32_word(const crc32_tables_t *t, uint32_t crc, uint32_t word)
{
    const uint32_t c = crc ^ word;
    const uint32_t i0 = c & 0xFFu;
    const uint32_t i1 = (c >> 8) & 0xFFu;
    const uint32_t i2 = (c >> 16) & 0xFFu;
    const uint32_t i3 = c >> 24;
    return t->t3[i0] ^ t->t2[i1] ^ t->t1[i2] ^ t->t0[i3];
}
#endif

/* One word per iteration, four independent slicing-by-4 lookups (tables.c crc32_word). */
uint32_t flexctl_hal_crc32(uint32_t crc, const uint32_t *data, uint32_t words)
{
#if defined(__ARM_ARCH_6M__)
    /* ARMv6-M has no scaled register offset: byte offsets from one base (the same lookups). Written
     * on the parameters: local copies cost GCC two moves per call here (docs/misra.md, Rule 17.8). */
    const uint32_t *end = data + words;
    const uint8_t *t = (const uint8_t *)flexctl_crc32_table;
    const uint32_t mask = 0x3FCu;
    while (data != end) {
        const uint32_t c = crc ^ *data++;
        crc = *(const uint32_t *)(t + 3072u + ((c << 2) & mask)) ^ *(const uint32_t *)(t + 2048u + ((c >> 6) & mask)) ^
              *(const uint32_t *)(t + 1024u + ((c >> 14) & mask)) ^ *(const uint32_t *)(t + ((c >> 22) & mask));
    }
    return crc;
#else
    /* ARMv7-M: four words per iteration; each word's four table indices are formed before its
     * four loads, so the loads issue back to back (the core pipelines consecutive loads). */
    uint32_t c = crc;
    const uint32_t *word = data;
    const uint32_t *const end = &data[words];
    const crc32_tables_t t = {flexctl_crc32_table[0], flexctl_crc32_table[1], flexctl_crc32_table[2], flexctl_crc32_table[3]};
    const uint32_t *const quads_end = &data[words & ~3u];
    while (word != quads_end) {
        c = crc32_word(&t, c, word[0]);
        c = crc32_word(&t, c, word[1]);
        c = crc32_word(&t, c, word[2]);
        c = crc32_word(&t, c, word[3]);
        word = &word[4];
    }
    while (word != end) {
        c = crc32_word(&t, c, *word);
        ++word;
    }
    return c;
#endif
}
#else
typedef char FLEXCTL_CRC_EMPTY_UNIT; /* ISO C: a translation unit must not be empty */
#endif
