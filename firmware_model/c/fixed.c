/*
 * fixed.c - the external definitions of the C99 inline primitives in fixed.h.
 *
 * C99 6.7.4: an inline definition in a header provides no external symbol; these extern
 * declarations in exactly one translation unit make this one emit it.
 */
#include "fixed.h"

extern void flexctl_sat_hit(uint32_t *sat);
extern int16_t flexctl_sat16(int64_t x, uint32_t *sat);
extern int32_t flexctl_sat32(int64_t x, uint32_t *sat);
extern int64_t flexctl_sat_abs(int64_t x, int64_t limit, uint32_t *sat);
extern int64_t flexctl_add64_sat(int64_t a, int64_t b, uint32_t *sat);
extern int64_t flexctl_rshift_round(int64_t x, unsigned shift);
extern int64_t flexctl_mul_gain(int64_t x, fixed_gain_t gain);
extern int64_t flexctl_rshift_round_var(int64_t x, unsigned shift);
extern int64_t flexctl_wrap_signed(int64_t x, unsigned bits);
extern int32_t flexctl_mod_floor(int32_t a, int32_t n);
