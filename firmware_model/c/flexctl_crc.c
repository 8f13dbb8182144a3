/*
 * flexctl_crc.c - the software default of flexctl_hal_crc32 (flexctl_crc.h). A board support
 * package with a CRC peripheral compiles with -DFLEXCTL_HAL_CRC32_EXTERNAL and links its own
 * definition instead (docs/firmware-cost.md has an STM32 one).
 */
#include "flexctl_crc.h"

#include "tables.h"

#define CRC32_POLY 0xEDB88320u /* reflected */
#define CRC32_X0 0x80000000u   /* the polynomial 1, reflected */

/* a * b mod P for reflected polynomials (zlib multmodp): the bits of a from x^0 up, b times x each step. */
static uint32_t multmodp(uint32_t a, uint32_t b)
{
    uint32_t m = CRC32_X0;
    uint32_t x = b;
    uint32_t p = 0u;
    while (m != 0u) {
        if ((a & m) != 0u) {
            p ^= x;
        }
        x = ((x & 1u) != 0u) ? ((x >> 1) ^ CRC32_POLY) : (x >> 1);
        m >>= 1;
    }
    return p;
}

void flexctl_crc32_shift_init(flexctl_crc32_shift_t *table, uint32_t words)
{
    uint32_t op = CRC32_X0;
    uint32_t square = CRC32_X0 >> 1; /* x^1 */
    uint64_t n = (uint64_t)words * 32u;
    uint32_t k;
    uint32_t v;
    while (n != 0u) { /* op = x^(32 words) mod P, square-and-multiply */
        if ((n & 1u) != 0u) {
            op = multmodp(op, square);
        }
        square = multmodp(square, square);
        n >>= 1;
    }
    for (k = 0u; k < 8u; ++k) {
        for (v = 0u; v < 16u; ++v) {
            table->nibble[k][v] = multmodp(v << (4u * k), op);
        }
    }
}

uint32_t flexctl_crc32_shift(const flexctl_crc32_shift_t *table, uint32_t reg)
{
    return table->nibble[0][reg & 0xFu] ^ table->nibble[1][(reg >> 4) & 0xFu] ^ table->nibble[2][(reg >> 8) & 0xFu] ^
           table->nibble[3][(reg >> 12) & 0xFu] ^ table->nibble[4][(reg >> 16) & 0xFu] ^ table->nibble[5][(reg >> 20) & 0xFu] ^
           table->nibble[6][(reg >> 24) & 0xFu] ^ table->nibble[7][reg >> 28];
}

#ifndef FLEXCTL_HAL_CRC32_EXTERNAL
#if !defined(__ARM_ARCH_6M__)
/* The four slicing-by-4 tables (tables.c flexctl_crc32_table), one pointer each: one base register per table. */
typedef struct {
    const uint32_t *t0;
    const uint32_t *t1;
    const uint32_t *t2;
    const uint32_t *t3;
} crc32_tables_t;

/* One word: its four table indices first, then the four loads back to back (the core pipelines
 * consecutive independent loads: 2 + 1 + 1 + 1 cycles), then the xors. */
static inline uint32_t crc32_word(const crc32_tables_t *t, uint32_t crc, uint32_t word)
{
    const uint32_t c = crc ^ word;
    const uint32_t i0 = c & 0xFFu;
    const uint32_t i1 = (c >> 8) & 0xFFu;
    const uint32_t i2 = (c >> 16) & 0xFFu;
    const uint32_t i3 = c >> 24;
    const uint32_t v3 = t->t3[i0];
    const uint32_t v2 = t->t2[i1];
    const uint32_t v1 = t->t1[i2];
    const uint32_t v0 = t->t0[i3];
    return (v3 ^ v2) ^ (v1 ^ v0);
}

#if defined(__ARM_ARCH_7EM__) && defined(__GNUC__)
/* crc32_word on *word, then *word = the next word (*next++), in the order the core runs fastest and
 * GCC does not keep: the four indices, the four table loads and the next word's load back to back
 * (2 + 1 + 1 + 1 + 1 cycles: consecutive independent loads pipeline), then the xors; 14 cycles a
 * word against 17 for GCC's interleaving (docs/firmware-cost.md "Weight integrity"). */
static inline uint32_t crc32_word_next(const crc32_tables_t *t, uint32_t crc, uint32_t *word, const uint32_t **next)
{
    const uint32_t *const t0 = t->t0;
    const uint32_t *const t1 = t->t1;
    const uint32_t *const t2 = t->t2;
    const uint32_t *const t3 = t->t3;
    uint32_t c = crc;
    uint32_t w = *word;
    const uint32_t *p = *next;
    uint32_t i0;
    uint32_t i1;
    uint32_t i2;
    uint32_t i3;
    __asm__("eor %[c], %[c], %[w]\n\t"
            "uxtb %[i0], %[c]\n\t"
            "ubfx %[i1], %[c], #8, #8\n\t"
            "ubfx %[i2], %[c], #16, #8\n\t"
            "lsrs %[i3], %[c], #24\n\t"
            "ldr %[i0], [%[t3], %[i0], lsl #2]\n\t"
            "ldr %[i1], [%[t2], %[i1], lsl #2]\n\t"
            "ldr %[i2], [%[t1], %[i2], lsl #2]\n\t"
            "ldr %[i3], [%[t0], %[i3], lsl #2]\n\t"
            "ldr %[w], [%[p]], #4\n\t"
            "eor %[c], %[i0], %[i1]\n\t"
            "eor %[i2], %[i2], %[i3]\n\t"
            "eor %[c], %[c], %[i2]"
            : [c] "+&r"(c), [w] "+&r"(w), [p] "+&r"(p), [i0] "=&r"(i0), [i1] "=&r"(i1), [i2] "=&r"(i2), [i3] "=&l"(i3)
            : [t0] "r"(t0), [t1] "r"(t1), [t2] "r"(t2), [t3] "r"(t3)
            : "cc", "memory");
    *word = w;
    *next = p;
    return c;
}
#endif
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
#elif defined(__ARM_ARCH_7EM__) && defined(__GNUC__)
    /* Cortex-M4/M7: the scheduled word step (crc32_word_next), eight per iteration, the (words - 1) mod 8
     * before them in runs of 4, 2 and 1 (each word at the loop's cost: a one-word loop costs 5 cycles a word
     * more); the last word has no next one to load (crc32_word, the reference path). */
    uint32_t c = crc;
    if (words != 0u) {
        const crc32_tables_t t = {flexctl_crc32_table[0], flexctl_crc32_table[1], flexctl_crc32_table[2], flexctl_crc32_table[3]};
        const uint32_t *next = &data[1];
        const uint32_t *const end = &data[words];
        const uint32_t rest = (words - 1u) & 7u;
        uint32_t w = data[0];
        if ((rest & 4u) != 0u) {
            c = crc32_word_next(&t, c, &w, &next);
            c = crc32_word_next(&t, c, &w, &next);
            c = crc32_word_next(&t, c, &w, &next);
            c = crc32_word_next(&t, c, &w, &next);
        }
        if ((rest & 2u) != 0u) {
            c = crc32_word_next(&t, c, &w, &next);
            c = crc32_word_next(&t, c, &w, &next);
        }
        if ((rest & 1u) != 0u) {
            c = crc32_word_next(&t, c, &w, &next);
        }
        while (next != end) {
            c = crc32_word_next(&t, c, &w, &next);
            c = crc32_word_next(&t, c, &w, &next);
            c = crc32_word_next(&t, c, &w, &next);
            c = crc32_word_next(&t, c, &w, &next);
            c = crc32_word_next(&t, c, &w, &next);
            c = crc32_word_next(&t, c, &w, &next);
            c = crc32_word_next(&t, c, &w, &next);
            c = crc32_word_next(&t, c, &w, &next);
        }
        c = crc32_word(&t, c, w);
    }
    return c;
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
