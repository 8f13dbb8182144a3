/*
 * tables.c - table lookups (tables.py TanhTable, flexctl_dtanh_q15, TrigTable, Crc32), integers only.
 * The entries themselves are in the generated flexctl_tables.c.
 */
#include "tables.h"

/* The external definitions of the inlines in tables.h. */
extern int32_t flexctl_tanh_q30(const tanh_table_t *table, int32_t x);
extern int16_t flexctl_tanh_q15(const tanh_table_t *table, int32_t x);
extern int32_t flexctl_dtanh_q15(int16_t y_q15);

/* Unsigned 32-bit phase (Q32 revolutions) of an encoder position in counts. */
uint32_t flexctl_trig_phase(const trig_table_t *table, int32_t counts)
{
    return (uint32_t)flexctl_mul_gain(flexctl_mod_floor(counts, table->counts_per_rev), table->phase_gain);
}

/* sin(2 pi phase / 2^32) in Q1.30 by linear interpolation (entry 1024 is the guard). */
int32_t flexctl_sin_phase_q30(uint32_t phase)
{
    const int32_t *t = flexctl_sine_values_q30;
    const unsigned frac_shift = PHASE_BITS - SINE_SEGMENTS_LOG2;
    const uint32_t i = phase >> frac_shift;
    const int64_t frac = (int64_t)(phase & ((1u << frac_shift) - 1u));
    return t[i] + (int32_t)flexctl_rshift_round((int64_t)(t[i + 1u] - t[i]) * frac, frac_shift);
}

/* sin(2 pi phase / 2^32) in Q15 (+1.0 clamped to 32767). */
int16_t flexctl_sin_phase_q15(uint32_t phase)
{
    return flexctl_sat16(flexctl_rshift_round(flexctl_sin_phase_q30(phase), TABLE_FRAC_BITS - 15u), 0);
}

/* sin of the encoder angle in Q15 (+1.0 clamped to 32767). */
int16_t flexctl_sin_q15(const trig_table_t *table, int32_t counts)
{
    return flexctl_sin_phase_q15(flexctl_trig_phase(table, counts));
}

/* cos of the encoder angle in Q15 (+1.0 clamped to 32767): sine a quarter turn ahead. */
int16_t flexctl_cos_q15(const trig_table_t *table, int32_t counts)
{
    return flexctl_sin_phase_q15(flexctl_trig_phase(table, counts) + TRIG_QUARTER_TURN); /* wraps mod 2^32 */
}

/* The CRC-32 over the weight image is flexctl_hal_crc32 (flexctl_crc.c), on flexctl_crc32_table. */
