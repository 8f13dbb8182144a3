/*
 * tables.c - table lookups (tables.py TanhTable, dtanh_q15, TrigTable, Crc32), integers only.
 * The entries themselves are in the generated flexctl_tables.c.
 */
#include "tables.h"

/* tanh of the int32 pre-activation x (Q.P) in Q1.30, in [-tanh(8), tanh(8)] * 2^30. */
int32_t tanh_q30(const tanh_table_t *table, int32_t x)
{
    const int32_t *t = tanh_values_q30;
    int32_t ax;
    int32_t i;
    int32_t y;

    if (x >= table->limit) {
        return t[TANH_SEGMENTS];
    }
    if (x <= -table->limit) {
        return -t[TANH_SEGMENTS];
    }
    ax = x < 0 ? -x : x; /* |x| < limit <= 2^30: no INT32_MIN negation */
    i = ax >> table->frac_shift;
    y = t[i] + (int32_t)rshift_round((int64_t)(t[i + 1] - t[i]) * (ax & table->frac_mask), table->frac_shift);
    return x < 0 ? -y : y;
}

/* tanh of x (Q.P) in Q15: floor(tanh_q30 / 2^15 + 0.5), +1.0 clamped to 32767 (not counted). */
int16_t tanh_q15(const tanh_table_t *table, int32_t x)
{
    return sat16(rshift_round(tanh_q30(table, x), TABLE_FRAC_BITS - 15), 0);
}

/* tanh' from the output: 1 - y^2 rounded to Q1.15, in [0, 32768] (int32: 1.0 fits). */
int32_t dtanh_q15(int16_t y_q15)
{
    return (int32_t)rshift_round(((int64_t)1 << 30) - (int64_t)y_q15 * y_q15, 15);
}

/* Unsigned 32-bit phase (Q32 revolutions) of an encoder position in counts. */
uint32_t trig_phase(const trig_table_t *table, int32_t counts)
{
    return (uint32_t)mul_gain(mod_floor(counts, table->counts_per_rev), table->phase_gain);
}

/* sin(2 pi phase / 2^32) in Q1.30 by linear interpolation (entry 1024 is the guard). */
int32_t sin_phase_q30(uint32_t phase)
{
    const int32_t *t = sine_values_q30;
    const unsigned frac_shift = PHASE_BITS - SINE_SEGMENTS_LOG2;
    const uint32_t i = phase >> frac_shift;
    const int64_t frac = (int64_t)(phase & ((1u << frac_shift) - 1u));
    return t[i] + (int32_t)rshift_round((int64_t)(t[i + 1] - t[i]) * frac, frac_shift);
}

/* sin of the encoder angle in Q15 (+1.0 clamped to 32767). */
int16_t sin_q15(const trig_table_t *table, int32_t counts)
{
    return sat16(rshift_round(sin_phase_q30(trig_phase(table, counts)), TABLE_FRAC_BITS - 15), 0);
}

/* cos of the encoder angle in Q15 (+1.0 clamped to 32767): sine a quarter turn ahead. */
int16_t cos_q15(const trig_table_t *table, int32_t counts)
{
    const uint32_t phase = trig_phase(table, counts) + (1u << (PHASE_BITS - 2)); /* wraps mod 2^32 */
    return sat16(rshift_round(sin_phase_q30(phase), TABLE_FRAC_BITS - 15), 0);
}

/* Feed word as 4 little-endian bytes: the four byte steps of tables.py Crc32.update_u32,
 * done as 4 independent slicing-by-4 lookups (the byte at offset b still has 3 - b bytes to
 * pass through, table crc32_table[3 - b]). */
static inline uint32_t crc32_word(uint32_t crc, uint32_t word)
{
    crc ^= word;
    return crc32_table[3][crc & 0xFFu] ^ crc32_table[2][(crc >> 8) & 0xFFu] ^ crc32_table[1][(crc >> 16) & 0xFFu] ^
           crc32_table[0][crc >> 24];
}

uint32_t crc32_update_u32(uint32_t crc, uint32_t word)
{
    return crc32_word(crc, word);
}

/* Feed each int32 as 4 little-endian two's-complement bytes. */
uint32_t crc32_update_words32(uint32_t crc, const int32_t *words, uint32_t count)
{
    uint32_t k;
    for (k = 0; k < count; ++k) {
        crc = crc32_word(crc, (uint32_t)words[k]);
    }
    return crc;
}

/* Feed each int64 as 8 little-endian two's-complement bytes (low word first). */
uint32_t crc32_update_words64(uint32_t crc, const int64_t *words, uint32_t count)
{
    uint32_t k;
    for (k = 0; k < count; ++k) {
        const uint64_t w = (uint64_t)words[k];
        crc = crc32_word(crc32_word(crc, (uint32_t)w), (uint32_t)(w >> 32));
    }
    return crc;
}
