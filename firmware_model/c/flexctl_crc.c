/*
 * flexctl_crc.c - the software default of flexctl_hal_crc32 (flexctl_crc.h). A board support
 * package with a CRC peripheral compiles with -DFLEXCTL_HAL_CRC32_EXTERNAL and links its own
 * definition instead (docs/firmware-cost.md has an STM32 one).
 */
#include "flexctl_crc.h"

#include "tables.h"

#ifndef FLEXCTL_HAL_CRC32_EXTERNAL
/* One word per iteration, four independent slicing-by-4 lookups (tables.c crc32_word). */
uint32_t flexctl_hal_crc32(uint32_t crc, const uint32_t *data, uint32_t words)
{
    const uint32_t *end = data + words;
#if defined(__ARM_ARCH_6M__)
    /* ARMv6-M has no scaled register offset: byte offsets from one base (the same lookups). */
    const uint8_t *t = (const uint8_t *)crc32_table;
    const uint32_t mask = 0x3FCu;
    while (data != end) {
        const uint32_t c = crc ^ *data++;
        crc = *(const uint32_t *)(t + 3072u + ((c << 2) & mask)) ^ *(const uint32_t *)(t + 2048u + ((c >> 6) & mask)) ^
              *(const uint32_t *)(t + 1024u + ((c >> 14) & mask)) ^ *(const uint32_t *)(t + ((c >> 22) & mask));
    }
#else
    /* ARMv7-M: two words per iteration (half the loop overhead, the table loads pipeline). */
    const uint32_t *t0 = crc32_table[0];
    const uint32_t *t1 = crc32_table[1];
    const uint32_t *t2 = crc32_table[2];
    const uint32_t *t3 = crc32_table[3];
    const uint32_t *pairs_end = data + (words & ~1u);
    while (data != pairs_end) {
        const uint32_t a = data[0];
        const uint32_t b = data[1];
        uint32_t c = crc ^ a;
        data += 2;
        crc = t3[c & 0xFFu] ^ t2[(c >> 8) & 0xFFu] ^ t1[(c >> 16) & 0xFFu] ^ t0[c >> 24];
        c = crc ^ b;
        crc = t3[c & 0xFFu] ^ t2[(c >> 8) & 0xFFu] ^ t1[(c >> 16) & 0xFFu] ^ t0[c >> 24];
    }
    if (data != end) {
        const uint32_t c = crc ^ *data;
        crc = t3[c & 0xFFu] ^ t2[(c >> 8) & 0xFFu] ^ t1[(c >> 16) & 0xFFu] ^ t0[c >> 24];
    }
#endif
    return crc;
}
#else
typedef char FLEXCTL_CRC_EMPTY_UNIT; /* ISO C: a translation unit must not be empty */
#endif
