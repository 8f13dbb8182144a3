/*
 * tables.h - lookup tables of the flexlink firmware (C twin of firmware_model/tables.py; its
 * functions and table names with the flexctl_ prefix, as fixed.h: dtanh_q15 -> flexctl_dtanh_q15).
 *
 * The table entries are generated from the Python tables by firmware_model/c_bundle.py into
 * flexctl_tables.c (one source of truth); the lookups below use only fixed.h arithmetic.
 * - tanh on [0, 8) in 1024 segments of 2^-7, entries Q1.30, linear interpolation, odd
 *   symmetry, constant beyond |x| >= 8; input Q(31-P).P, output Q30 or Q15.
 * - sine over one revolution in 1024 segments, entries Q1.30 plus a guard entry, indexed by a
 *   32-bit phase (Q32 revolutions) computed from encoder counts.
 * - CRC-32 (reflected, poly 0xEDB88320, as zlib) with slicing-by-4 tables: flexctl_crc32_table[0] is
 *   the byte table of tables.py Crc32, flexctl_crc32_table[k][n] = (t[k-1][n] >> 8) ^ t[0][t[k-1][n] & 0xFF]
 *   advances a byte through k more zero bytes, so one 32-bit word takes 4 independent lookups
 *   instead of 4 dependent byte steps (the same CRC); the loop is flexctl_hal_crc32 (flexctl_crc.c).
 */
#ifndef TABLES_H
#define TABLES_H

#include <stdint.h>

#include "fixed.h"

#define TABLE_FRAC_BITS 30u     /* table entries are Q1.30 in int32 */
#define TANH_SEGMENT_LOG2 7     /* tanh segments are 2^-7 wide */
#define TANH_SEGMENTS 1024      /* segments covering [0, 8) */
#define SINE_SEGMENTS_LOG2 10u  /* 2^10 sine segments per revolution */
#define PHASE_BITS 32u          /* phase: unsigned Q32 fraction of a revolution */
#define TRIG_QUARTER_TURN ((uint32_t)1 << (PHASE_BITS - 2u)) /* cos(a) = sin(a + a quarter turn), phases wrap mod 2^32 */
#define CRC32_INIT 0xFFFFFFFFu  /* start value; the finished CRC is crc ^ CRC32_INIT */

extern const int32_t flexctl_tanh_values_q30[TANH_SEGMENTS + 1];            /* round(tanh(i/128) 2^30) */
extern const int32_t flexctl_sine_values_q30[((uint32_t)1 << SINE_SEGMENTS_LOG2) + 1u]; /* round(sin(2 pi i/1024) 2^30) */
extern const uint32_t flexctl_crc32_table[4][256];

/* TanhTable for pre-activations with P fractional bits (tables.py TanhTable slots). */
typedef struct {
    uint8_t frac_shift; /* P - 7: pre-activation LSBs per segment, as a shift */
    int32_t frac_mask;  /* 2^frac_shift - 1 */
    int32_t limit;      /* 1024 << frac_shift: |x| >= limit returns tanh(8) */
} tanh_table_t;

/* TrigTable for an encoder of counts_per_rev counts (tables.py TrigTable slots). */
typedef struct {
    int32_t counts_per_rev;   /* N, 4..2^24 */
    fixed_gain_t phase_gain;  /* counts mod N -> Q32 phase, round(2^32 / N) */
} trig_table_t;

/* The tanh and tanh' lookups are C99 inlines (the forward pass and the backprop call them nine times a step);
 * tables.c has their external definitions. */
/* tanh of the int32 pre-activation x (Q.P) in Q1.30, in [-tanh(8), tanh(8)] * 2^30. */
inline int32_t flexctl_tanh_q30(const tanh_table_t *table, int32_t x)
{
    const int32_t *t = flexctl_tanh_values_q30;
    int32_t ax;
    int32_t i;
    int32_t y;

    if (x >= table->limit) {
        return t[TANH_SEGMENTS];
    }
    if (x <= -table->limit) {
        return -t[TANH_SEGMENTS];
    }
    ax = (x < 0) ? -x : x; /* |x| < limit <= 2^30: no INT32_MIN negation */
    i = ax >> table->frac_shift;
    y = t[i] + (int32_t)flexctl_rshift_round((int64_t)(t[i + 1] - t[i]) * (ax & table->frac_mask), table->frac_shift);
    return (x < 0) ? -y : y;
}

/* tanh of x (Q.P) in Q15: floor(flexctl_tanh_q30 / 2^15 + 0.5), +1.0 clamped to 32767 (not counted). */
inline int16_t flexctl_tanh_q15(const tanh_table_t *table, int32_t x)
{
    return flexctl_sat16(flexctl_rshift_round(flexctl_tanh_q30(table, x), TABLE_FRAC_BITS - 15u), 0);
}

/* tanh' from the output: 1 - y^2 rounded to Q1.15, in [0, 32768] (int32: 1.0 fits). */
inline int32_t flexctl_dtanh_q15(int16_t y_q15)
{
    return (int32_t)flexctl_rshift_round(((int64_t)1 << 30) - (int64_t)y_q15 * y_q15, 15);
}

uint32_t flexctl_trig_phase(const trig_table_t *table, int32_t counts);
int32_t flexctl_sin_phase_q30(uint32_t phase);
/* sin of a phase in Q15; flexctl_sin_q15 / flexctl_cos_q15 of an angle are it at the phase (+ TRIG_QUARTER_TURN). */
int16_t flexctl_sin_phase_q15(uint32_t phase);
int16_t flexctl_sin_q15(const trig_table_t *table, int32_t counts);
int16_t flexctl_cos_q15(const trig_table_t *table, int32_t counts);

#endif /* TABLES_H */
