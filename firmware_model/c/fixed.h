/*
 * fixed.h - fixed-point primitives of the flexlink firmware (C twin of firmware_model/fixed.py).
 *
 * Function for function the semantics of fixed.py, named flexctl_<fixed.py name> (sat16 ->
 * flexctl_sat16): every external symbol of the controller library carries the flexctl_ prefix.
 * See docs/fixed-point.md.
 * - Every narrowing store goes through flexctl_sat16 / flexctl_sat32 / flexctl_sat_abs; a clamp is counted in
 *   *sat (a uint32_t saturating counter; NULL: not counted).
 * - int32 x int32 products are formed in int64 (never overflow); accumulation saturates at
 *   the int64 limits (flexctl_add64_sat). fixed.py's mac64 has no C twin: the only dot products
 *   (flexctl.c dot_q15) are plain sums that provably stay below 2^52.
 * - flexctl_rshift_round is round-half-up: floor((x + 2^(s-1)) / 2^s), computed without the sum.
 * - Signed >> must be an arithmetic shift (floor division by 2^s). C99 leaves it
 *   implementation-defined (6.5.7p5); GCC and Clang define it as arithmetic and ARM's ASR is.
 *   FIXED_ASR_CHECK below refuses to compile on any other compiler (FIXED_WRAP_CHECK likewise
 *   for the modulo conversion of a uint32 to int32).
 *
 * Build-time helpers of fixed.py (to_fixed, make_gain, to_float) have no C counterpart: the
 * constants arrive already quantised in the generated flexctl_params.h.
 *
 * The functions are C99 inline definitions; fixed.c provides the one external definition of
 * each, so a call the compiler does not inline still links.
 */
#ifndef FIXED_H
#define FIXED_H

#include <stddef.h>
#include <stdint.h>

/* Compile-time checks (C99 has no _Static_assert: a negative array size is the error). */
typedef char FIXED_ASR_CHECK_INT32[((int32_t)-5 >> 1) == (int32_t)-3 ? 1 : -1];
typedef char FIXED_ASR_CHECK_INT64[((int64_t)-5 >> 1) == (int64_t)-3 ? 1 : -1];
/* Converting an out-of-range unsigned value to a signed type is implementation-defined too
 * (6.3.1.3p3); GCC and Clang wrap modulo 2^N, which flexctl.c descend relies on (a forward weight
 * assembled as the uint32 low word of a shift). */
typedef char FIXED_WRAP_CHECK_INT32[(int32_t)(uint32_t)0xFFFFFFFEu == (int32_t)-2 ? 1 : -1];

/* Unroll the loop that follows up to 10 times (GCC: the nine inputs and the bias of a hidden row unroll
 * completely; a no-op elsewhere and on ARMv6-M, where the unrolled code spills and costs stack): the loop overhead of
 * a short multiply-accumulate loop is half its cost. */
#if defined(__GNUC__) && !defined(__ARM_ARCH_6M__)
#define FLEXCTL_UNROLL _Pragma("GCC unroll 10")
#else
#define FLEXCTL_UNROLL
#endif

/* A build-time constant multiplier: y = flexctl_rshift_round(x * mant, shift) (fixed.py FixedGain). */
typedef struct {
    int32_t mant;  /* signed mantissa, |mant| <= 2^31 - 1 */
    uint8_t shift; /* 0..62 */
} fixed_gain_t;

/* Count one saturation in *sat (saturating at 2^32 - 1); NULL: not counted (SatCounter.hit). */
inline void flexctl_sat_hit(uint32_t *sat)
{
    if ((sat != NULL) && (*sat != UINT32_MAX)) {
        *sat += 1u;
    }
}

/* x clamped to [-32768, 32767]; a clamp is counted in *sat. */
inline int16_t flexctl_sat16(int64_t x, uint32_t *sat)
{
    if (x > INT16_MAX) {
        flexctl_sat_hit(sat);
        return INT16_MAX;
    }
    if (x < INT16_MIN) {
        flexctl_sat_hit(sat);
        return INT16_MIN;
    }
    return (int16_t)x;
}

/* x clamped to [-2^31, 2^31 - 1]; a clamp is counted in *sat. */
inline int32_t flexctl_sat32(int64_t x, uint32_t *sat)
{
    if (x > INT32_MAX) {
        flexctl_sat_hit(sat);
        return INT32_MAX;
    }
    if (x < INT32_MIN) {
        flexctl_sat_hit(sat);
        return INT32_MIN;
    }
    return (int32_t)x;
}

/* x clamped to [-limit, limit] (0 < limit < 2^63); a clamp is counted in *sat. */
inline int64_t flexctl_sat_abs(int64_t x, int64_t limit, uint32_t *sat)
{
    if (x > limit) {
        flexctl_sat_hit(sat);
        return limit;
    }
    if (x < -limit) {
        flexctl_sat_hit(sat);
        return -limit;
    }
    return x;
}

/* a + b saturated to the int64 range (the overflow test never forms the overflowing sum). */
inline int64_t flexctl_add64_sat(int64_t a, int64_t b, uint32_t *sat)
{
    if ((b > 0) && (a > (INT64_MAX - b))) {
        flexctl_sat_hit(sat);
        return INT64_MAX;
    }
    if ((b < 0) && (a < (INT64_MIN - b))) {
        flexctl_sat_hit(sat);
        return INT64_MIN;
    }
    return a + b;
}

/* Round-half-up arithmetic right shift of an int64, shift 0..62 (0: x unchanged):
 * (x >> shift) + ((x >> (shift - 1)) & 1), the rounding constant is never added. Written with
 * the common shift y = x >> (shift - 1) done once: (y >> 1) + (y & 1), the same value. */
inline int64_t flexctl_rshift_round(int64_t x, unsigned shift)
{
    int64_t y;
    if (shift == 0u) {
        return x;
    }
    y = x >> (shift - 1u);
    return (y >> 1) + (y & 1);
}

/* flexctl_rshift_round for a shift only known at run time, at the step's hot call sites (the same value). On
 * ARMv7E-M a shift 1..32: y = x >> (shift - 1) as lo >> k | hi << (32 - k) (a register LSL by 32 gives 0) and
 * hi >> k, then (y >> 1) + (y & 1) as ASRS/RRXS (the carry is y & 1) and ADCS/ADC: 9 instructions against 16 for
 * GCC's code of the C. Always inlined (the assembly would count as a long body to GCC's inliner). */
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
inline int64_t flexctl_rshift_round_var(int64_t x, unsigned shift)
{
#if defined(__ARM_ARCH_7EM__) && defined(__GNUC__) && !defined(FLEXCTL_REFERENCE)
    if ((shift - 1u) < 32u) {
        uint32_t lo = (uint32_t)(uint64_t)x;
        uint32_t hi = (uint32_t)((uint64_t)x >> 32);
        uint32_t t;
        __asm__("lsr %[lo], %[lo], %[k]\n\t"
                "rsb %[t], %[k], #32\n\t"
                "lsl %[t], %[hi], %[t]\n\t"
                "orr %[lo], %[lo], %[t]\n\t"
                "asr %[hi], %[hi], %[k]\n\t"
                "asrs %[hi], %[hi], #1\n\t"
                "rrxs %[lo], %[lo]\n\t"
                "adcs %[lo], %[lo], #0\n\t"
                "adc %[hi], %[hi], #0"
                : [lo] "+&r"(lo), [hi] "+&r"(hi), [t] "=&r"(t)
                : [k] "r"(shift - 1u)
                : "cc");
        return (int64_t)(((uint64_t)hi << 32) | lo);
    }
#endif
    return flexctl_rshift_round(x, shift);
}

/* x times a build-time constant, rounded half up; int64 result (saturate before storing).
 * The caller keeps |x| within the bound the gain was built for, so x * mant fits int64. */
inline int64_t flexctl_mul_gain(int64_t x, fixed_gain_t gain)
{
    return flexctl_rshift_round(x * gain.mant, gain.shift);
}

/* x wrapped into [-2^(bits-1), 2^(bits-1)), bits 2..62: ((x + 2^(bits-1)) mod 2^bits) - 2^(bits-1),
 * computed in uint64 (where wrapping is defined); the result converts back to int64 exactly. */
inline int64_t flexctl_wrap_signed(int64_t x, unsigned bits)
{
    const uint64_t half = (uint64_t)1 << (bits - 1u);
    const uint64_t mask = ((uint64_t)1 << bits) - 1u;
    return (int64_t)(((uint64_t)x + half) & mask) - (int64_t)half;
}

/* a mod n in [0, n) for n > 0 (C's % truncates towards zero). */
inline int32_t flexctl_mod_floor(int32_t a, int32_t n)
{
    int32_t r = a % n;
    if (r < 0) {
        r += n;
    }
    return r;
}

#endif /* FIXED_H */
