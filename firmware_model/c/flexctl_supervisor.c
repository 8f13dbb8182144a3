/*
 * flexctl_supervisor.c - the learning supervisor (flexctl_supervisor.h), the C twin of
 * firmware_model/supervisor.py FixedSupervisor: same order, same roundings, bit-identical.
 */
#include "flexctl_supervisor.h"

#include "flexctl_crc.h"

#define COLUMNS ((uint32_t)FLEXCTL_INPUTS + 1u)

static uint32_t count(uint32_t counter)
{
    return (counter == UINT32_MAX) ? counter : (counter + 1u);
}

/* CRC-32 of the snapshot masters in use (int64 LE, low word first; hidden then output). */
static uint32_t snapshot_crc(const flexctl_t *ctl)
{
    const uint32_t h = ctl->params->hidden_units;
    uint32_t c = flexctl_hal_crc32(CRC32_INIT, (const uint32_t *)ctl->supervisor.snapshot.hidden_qm, 2u * h * COLUMNS);
    c = flexctl_hal_crc32(c, (const uint32_t *)ctl->supervisor.snapshot.output_qm, 2u * (h + 1u));
    return c ^ CRC32_INIT;
}

/* snapshot_crc of the controller's masters from the masters' register the step (or the weight load) just sealed,
 * without a pass over them: the register is zero-started, so by CRC linearity (flexctl_crc.h) the CRC-32 from
 * CRC32_INIT is T^(master words)(CRC32_INIT) ^ register ^ CRC32_INIT (eight nibble lookups). Every caller runs
 * right after seal_weights: a master corrupted since then gives the copy a CRC it does not match (the fallback
 * then takes the initial weights), never a CRC of corrupted values. */
static uint32_t sealed_master_crc(const flexctl_t *ctl)
{
    return flexctl_crc32_shift(&ctl->master_shift, CRC32_INIT) ^ ctl->master_crc_reg ^ CRC32_INIT;
}

/* Round-half-up shift of an int32 by 1..31 in 32 bits (flexctl_rshift_round's value; no overflow): the C
 * reference, which every build without the ARMv7-M path below runs. */
static inline int32_t round_shift_reference(int32_t w, unsigned shift)
{
    const int32_t y = w >> (shift - 1u);
    return (y >> 1) + (y & 1);
}

/* total + the squares of round_shift_reference(w[k], shift), k < n: |r| < 2^26, r^2 < 2^52 (norm_sq). */
static int64_t add_rounded_squares_reference(int64_t total, const int32_t *w, uint32_t n, unsigned shift)
{
    int64_t sum = total;
    uint32_t k;
    FLEXCTL_UNROLL
    for (k = 0u; k < n; ++k) {
        const int32_t r = round_shift_reference(w[k], shift);
        sum += (int64_t)r * r;
    }
    return sum;
}

#if (defined(__ARM_ARCH_7EM__) || defined(__ARM_ARCH_7M__)) && defined(__GNUC__) && !defined(FLEXCTL_REFERENCE)
/* ARMv7-M: the same sum, four weights per step: their four loads back to back (pipelined: 5 cycles), then per
 * weight ASRS by the shift register, which leaves the last bit shifted out (bit shift - 1 of w, the reference's
 * y & 1) in the carry, ADC to add it to w >> shift (the reference's y >> 1), and one SMLAL: 4.25 cycles a weight
 * against 5.7 for GCC's code of the reference; the n mod 4 last ones by the reference (the pointer steps
 * in the last load's write-back: no address stall). Equal to the reference for
 * every int32 and shift 1..31 (asrs/adc is (y >> 1) + (y & 1) of y = w >> (shift - 1)); run through every
 * supervisor golden on the emulated M4 (tests/firmware_model/test_cortex_m_controller.py). */
static inline int64_t add_rounded_squares(int64_t total, const int32_t *w, uint32_t n, unsigned shift)
{
    uint32_t lo = (uint32_t)(uint64_t)total;
    uint32_t hi = (uint32_t)((uint64_t)total >> 32);
    const int32_t *p = w;
    const int32_t *const quads_end = &w[n & ~3u];
    uint64_t sum;
    while (p != quads_end) {
        int32_t a;
        int32_t b;
        int32_t c;
        int32_t d;
        __asm__("ldr %[b], [%[p], #4]\n\t"
                "ldr %[c], [%[p], #8]\n\t"
                "ldr %[d], [%[p], #12]\n\t"
                "ldr %[a], [%[p]], #16\n\t"
                "asrs %[a], %[a], %[s]\n\t"
                "adc %[a], %[a], #0\n\t"
                "smlal %[lo], %[hi], %[a], %[a]\n\t"
                "asrs %[b], %[b], %[s]\n\t"
                "adc %[b], %[b], #0\n\t"
                "smlal %[lo], %[hi], %[b], %[b]\n\t"
                "asrs %[c], %[c], %[s]\n\t"
                "adc %[c], %[c], #0\n\t"
                "smlal %[lo], %[hi], %[c], %[c]\n\t"
                "asrs %[d], %[d], %[s]\n\t"
                "adc %[d], %[d], #0\n\t"
                "smlal %[lo], %[hi], %[d], %[d]"
                : [lo] "+r"(lo), [hi] "+r"(hi), [p] "+r"(p), [a] "=&r"(a), [b] "=&r"(b), [c] "=&r"(c), [d] "=&r"(d)
                : [s] "r"(shift)
                : "cc", "memory");
    }
    sum = ((uint64_t)hi << 32) | lo;
    return add_rounded_squares_reference((int64_t)sum, p, n & 3u, shift);
}
#else
static inline int64_t add_rounded_squares(int64_t total, const int32_t *w, uint32_t n, unsigned shift)
{
    return add_rounded_squares_reference(total, w, n, shift);
}
#endif

/* Sum of the squares of the forward weights rounded to Q.n, in Q.(2 n): |r| < 2^26, r^2 < 2^52, at most
 * 353 terms < 2^61, so a plain int64 sum (supervisor.py FixedSupervisor.norm_sq). */
static int64_t norm_sq(const flexctl_t *ctl)
{
    const uint32_t h = ctl->params->hidden_units;
    const unsigned shift = ctl->params->supervisor.norm_shift;
    const int64_t hidden = add_rounded_squares(0, ctl->w_hidden_qw, h * COLUMNS, shift);
    return add_rounded_squares(hidden, ctl->w_output_qw, h + 1u, shift);
}

/* Freeze learning and fall back: to the snapshot if its CRC matches, else to the initial weights. */
static void trip(flexctl_t *ctl)
{
    flexctl_supervisor_t *s = &ctl->supervisor;
    const uint32_t crc = snapshot_crc(ctl);
    s->law_active = ctl->params->supervisor.fixed_gain;
    ctl->learning_enabled = 0u;
    s->freezes = count(s->freezes);
    s->since_snapshot = 0u;
    s->cost_filtered_qs = s->cost_snapshot_qs;
    if (crc == s->snapshot_crc32) {
        s->fallbacks = count(s->fallbacks);
        (void)flexctl_restore_weights(ctl, &s->snapshot);
    } else {
        s->crc_mismatches = count(s->crc_mismatches);
        (void)flexctl_restore_weights(ctl, ctl->initial_weights);
    }
}

void flexctl_supervisor_clear(flexctl_t *ctl)
{
    flexctl_supervisor_t *s = &ctl->supervisor;
    uint32_t k;
    for (k = 0u; k < ((uint32_t)FLEXCTL_MAX_HIDDEN * COLUMNS); ++k) {
        s->snapshot.hidden_qm[k] = 0;
    }
    for (k = 0u; k < ((uint32_t)FLEXCTL_MAX_HIDDEN + 1u); ++k) {
        s->snapshot.output_qm[k] = 0;
    }
    s->snapshot_crc32 = 0u;
    s->since_snapshot = 0u;
    s->cost_filtered_qs = 0;
    s->cost_snapshot_qs = 0;
    s->freezes = 0u;
    s->fallbacks = 0u;
    s->crc_mismatches = 0u;
    s->law_active = 0u;
}

void flexctl_supervisor_resume(flexctl_t *ctl)
{
    ctl->supervisor.law_active = 0u;
}

int16_t flexctl_supervisor_law_q15(flexctl_t *ctl, int32_t strain_diff)
{
    const flexctl_supervisor_params_t *p = &ctl->params->supervisor;
    int64_t acc = flexctl_add64_sat(flexctl_mul_gain(ctl->e_tip_qs, p->law_kp), flexctl_mul_gain(ctl->v_hub_qs, p->law_kd),
                                    &ctl->sat);
    acc = flexctl_add64_sat(acc, flexctl_mul_gain(strain_diff, p->law_ks), &ctl->sat);
    ctl->clamp = 0u;
    return flexctl_sat16(acc, &ctl->clamp);
}

/* dst[0..n) = src[0..n) (masters), the C reference. */
static void copy_masters_reference(int64_t *dst, const int64_t *src, uint32_t n)
{
    uint32_t k;
    for (k = 0u; k < n; ++k) {
        dst[k] = src[k];
    }
}

#if (defined(__ARM_ARCH_7EM__) || defined(__ARM_ARCH_7M__)) && defined(__GNUC__) && !defined(FLEXCTL_REFERENCE)
/* ARMv7-M: four masters (eight words) per LDM/STM pair, 18 cycles against 24 for GCC's LDRD/STRD pairs; the n mod 4
 * last ones by the reference. The snapshot step (every snapshot_steps learning steps) is the control interrupt's
 * worst case (docs/pil.md); its copy is 178 words for H = 8. */
static void copy_masters(int64_t *dst, const int64_t *src, uint32_t n)
{
    int64_t *d = dst;
    const int64_t *p = src;
    const int64_t *const quads_end = &src[n & ~3u];
    FLEXCTL_UNROLL
    while (p != quads_end) {
        __asm__("ldmia %[p]!, {r4, r5, r6, r7, r8, r9, r10, r11}\n\t"
                "stmia %[d]!, {r4, r5, r6, r7, r8, r9, r10, r11}"
                : [p] "+r"(p), [d] "+r"(d)
                :
                : "r4", "r5", "r6", "r7", "r8", "r9", "r10", "r11", "memory");
    }
    copy_masters_reference(d, p, n & 3u);
}
#else
static void copy_masters(int64_t *dst, const int64_t *src, uint32_t n)
{
    copy_masters_reference(dst, src, n);
}
#endif

void flexctl_supervisor_snapshot(flexctl_t *ctl)
{
    flexctl_supervisor_t *s = &ctl->supervisor;
    const uint32_t n_hidden = ctl->params->hidden_units * COLUMNS;
    const uint32_t n_output = ctl->params->hidden_units + 1u;
    copy_masters(s->snapshot.hidden_qm, ctl->master.hidden_qm, n_hidden);
    copy_masters(s->snapshot.output_qm, ctl->master.output_qm, n_output);
    s->snapshot_crc32 = sealed_master_crc(ctl);
    s->cost_snapshot_qs = s->cost_filtered_qs;
    s->since_snapshot = 0u;
}

void flexctl_supervisor_after_learn(flexctl_t *ctl)
{
    const flexctl_supervisor_params_t *p = &ctl->params->supervisor;
    flexctl_supervisor_t *s = &ctl->supervisor;
    if (p->enabled != 0u) {
        const int64_t j = (int64_t)ctl->cost_tip_qs + ctl->cost_torque_qs + ctl->cost_velocity_qs + ctl->cost_strain_rate_qs;
        const int32_t jf = flexctl_sat32((int64_t)s->cost_filtered_qs +
                                             flexctl_mul_gain((int64_t)flexctl_sat32(j, NULL) - s->cost_filtered_qs, p->cost_alpha),
                                         NULL);
        s->cost_filtered_qs = jf;
        if ((norm_sq(ctl) > p->norm_sq_limit) || (((int64_t)jf - s->cost_snapshot_qs) > p->cost_rise_limit_qs)) {
            trip(ctl);
        } else {
            s->since_snapshot += 1u;
            if (s->since_snapshot >= p->snapshot_steps) {
                flexctl_supervisor_snapshot(ctl);
            }
        }
    }
}
