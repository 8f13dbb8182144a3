/*
 * flexctl.c - the ANN tip controller in fixed point: docs/controller.md in integers, the C
 * twin of firmware_model/fixed_controller.py (same steps, same order, same roundings and
 * saturations, so every output, weight and counter is bit-identical).
 *
 * The stored inputs x_q15, hidden activations h_q15 and output o_q15 of step k-1 are the
 * ones learned from in step k: learning (step 4) runs before step 5 overwrites them, so the
 * C keeps one copy where the Python model keeps a current and a previous list.
 */
#include "flexctl.h"
#include "flexctl_crc.h"
#include "flexctl_supervisor.h"

#define Q15_SHIFT 15u
#define COUNTER_MAX UINT32_MAX
#define COLUMNS ((uint32_t)FLEXCTL_INPUTS + 1u) /* FLEXCTL_COLUMNS, unsigned */

/* The weight update (descend: one call per neuron, 89 weights per learning step at H = 8) is
 * inlined into learn even at -O2, where GCC would call it (GCC and Clang; else static inline). */
/* The weight check and the full-state cost's functions run once per step outside learn: kept out of
 * line so their frames are not added to the step's deepest one (learn's; the M0+ step stack stays
 * within 512 bytes). */
#if defined(__GNUC__)
#define FLEXCTL_HOT_INLINE static inline __attribute__((always_inline))
#define FLEXCTL_OUT_OF_LINE static __attribute__((noinline))
#if defined(__ARM_ARCH_6M__)
#define FLEXCTL_OUT_OF_LINE_ON_M0 static __attribute__((noinline))
#endif
#else
#define FLEXCTL_HOT_INLINE static inline
#define FLEXCTL_OUT_OF_LINE static
#endif
#ifndef FLEXCTL_OUT_OF_LINE_ON_M0
#define FLEXCTL_OUT_OF_LINE_ON_M0 static
#endif

static uint32_t bump(uint32_t counter)
{
    return (counter == COUNTER_MAX) ? counter : (counter + 1u);
}

/* SafetyMonitor.fault: latch FAULT with code (the first fault's code is kept). */
static void fault(flexctl_t *ctl, uint8_t code)
{
    if (ctl->state != FLEXCTL_STATE_FAULT) {
        ctl->state = FLEXCTL_STATE_FAULT;
        ctl->fault_code = code;
        ctl->faults = bump(ctl->faults);
    }
}

/* The weight image is the forward weights (int32 LE, hidden then output) then the masters (int64 LE,
 * low word first), as they lie in memory; its CRC-32 runs through the HAL hook (flexctl_crc.h) in two
 * registers: the forward weights' (from CRC32_INIT) and the masters' (zero-started). */
static uint32_t forward_reg(const flexctl_t *ctl)
{
    const uint32_t h = ctl->params->hidden_units;
    const uint32_t c = flexctl_hal_crc32(CRC32_INIT, (const uint32_t *)ctl->w_hidden_qw, h * COLUMNS);
    return flexctl_hal_crc32(c, (const uint32_t *)ctl->w_output_qw, h + 1u);
}

static uint32_t master_reg(const flexctl_t *ctl)
{
    const uint32_t h = ctl->params->hidden_units;
    const uint32_t c = flexctl_hal_crc32(0u, (const uint32_t *)ctl->master.hidden_qm, 2u * h * COLUMNS);
    return flexctl_hal_crc32(c, (const uint32_t *)ctl->master.output_qm, 2u * (h + 1u));
}

/* The image CRC from the two registers: T^(master words)(forward) ^ masters, finished. */
static uint32_t image_crc(const flexctl_t *ctl)
{
    return flexctl_crc32_shift(&ctl->master_shift, ctl->forward_crc_reg) ^ ctl->master_crc_reg ^ CRC32_INIT;
}

/* Both registers and the image CRC of the weights as they are (after a restore). */
static void seal_weights(flexctl_t *ctl)
{
    ctl->forward_crc_reg = forward_reg(ctl);
    ctl->master_crc_reg = master_reg(ctl);
    ctl->weight_crc32 = image_crc(ctl);
}

/* The forward weight a master rounds to: flexctl_rshift_round(m, M - W) written as in descend. */
static inline int32_t forward_of(int64_t m, unsigned shift, uint32_t half, uint32_t up)
{
    const uint64_t v = (uint64_t)m + half;
    return (int32_t)(((uint32_t)v >> shift) | ((uint32_t)(v >> 32) * up));
}

/* Before a weight is used (docs/firmware-cost.md "Weight integrity"): a learning step uses the
 * masters and the output forward weights (backprop), and re-derives every forward weight from the
 * masters, so it checks the masters' register and that each output weight is its master rounded; any
 * other step uses only the forward weights and checks their register. Nonzero when intact. */
FLEXCTL_OUT_OF_LINE uint8_t weights_intact(const flexctl_t *ctl, uint8_t learns)
{
    uint8_t ok;
    if (learns != 0u) {
        const flexctl_params_t *p = ctl->params;
        const unsigned shift = p->master_shift;
        const uint32_t half = ((uint32_t)1 << shift) >> 1;
        const uint32_t up = (uint32_t)((uint64_t)1 << (32u - shift));
        uint32_t j;
        ok = (master_reg(ctl) == ctl->master_crc_reg) ? 1u : 0u;
        for (j = 0u; j <= p->hidden_units; ++j) {
            if (ctl->w_output_qw[j] != forward_of(ctl->master.output_qm[j], shift, half, up)) {
                ok = 0u;
            }
        }
    } else {
        ok = (forward_reg(ctl) == ctl->forward_crc_reg) ? 1u : 0u;
    }
    return ok;
}

static void full_state_clear(flexctl_t *ctl); /* the full-state cost's block below */

static void clear_estimators(flexctl_t *ctl)
{
    ctl->first_sample = 1u;
    ctl->tustin_x_qv = 0;
    ctl->observer_p_qp = 0;
    ctl->observer_v_qv = 0;
    ctl->v_hub_qs = 0;
    ctl->encoder_prev = 0;
    ctl->strain0_prev = 0;
    full_state_clear(ctl);
}

static void clear_history(flexctl_t *ctl)
{
    ctl->prev_ran = 0u;
    ctl->o_q15 = 0;
    ctl->torque_prev_q15 = 0;
    ctl->tau_prev_qs = 0;
}

/* Eq. 5 in counts/s Q.8 (exact when 2^8 / T is an integer); returns v in rad/s Q.S. The state
 * is saturated at +-2^60 (counted), so -2 x + 2k y always fits int64. */
static int32_t tustin(flexctl_t *ctl, int32_t y_counts)
{
    const flexctl_params_t *p = ctl->params;
    const int64_t two_over_t_y = 2 * (int64_t)p->inv_period_qv * y_counts;
    const int64_t x = ctl->tustin_x_qv;
    int64_t v_qv = (-2 * x) + two_over_t_y;
    ctl->tustin_x_qv = flexctl_sat_abs(-x + two_over_t_y, p->tustin_state_limit_qv, &ctl->sat);
    v_qv = flexctl_sat_abs(v_qv, p->velocity_counts_limit_qv, &ctl->sat);
    return flexctl_sat32(flexctl_mul_gain(v_qv, p->rad_per_count_v), &ctl->sat);
}

/* Backward difference [rad/s Q.S] and first-order low-pass v += a (v_raw - v). */
static int32_t filtered(flexctl_t *ctl, int32_t y_counts)
{
    const flexctl_params_t *p = ctl->params;
    const int32_t raw = flexctl_sat32(flexctl_mul_gain((int64_t)y_counts - ctl->encoder_prev, p->rad_per_count_dt), &ctl->sat);
    const int32_t v = ctl->v_hub_qs;
    return flexctl_sat32(v + flexctl_mul_gain((int64_t)raw - v, p->velocity_alpha), &ctl->sat);
}

/* Tracking observer in counts: e = wrap(y - p), p += T v + g1 e, v += (g2 / T) e. Position Q.16
 * wrapped to 48 bits, error saturated at 2^23 counts, velocity counts/s Q.8 saturated like
 * Tustin's; returns v in rad/s Q.S. */
static int32_t observer(flexctl_t *ctl, int32_t y_counts)
{
    const flexctl_params_t *p = ctl->params;
    uint32_t *sat = &ctl->sat;
    int64_t e = flexctl_wrap_signed((int64_t)y_counts * ((int64_t)1 << FLEXCTL_OBSERVER_POSITION_FRAC_BITS) - ctl->observer_p_qp,
                            FLEXCTL_OBSERVER_POSITION_BITS);
    int64_t position;
    int64_t v_qv = ctl->observer_v_qv;
    e = flexctl_sat_abs(e, p->observer_error_limit_qp, sat);
    position = ctl->observer_p_qp + flexctl_mul_gain(v_qv, p->observer_period) + flexctl_mul_gain(e, p->observer_g1);
    ctl->observer_p_qp = flexctl_wrap_signed(position, FLEXCTL_OBSERVER_POSITION_BITS);
    v_qv = flexctl_sat_abs(v_qv + flexctl_mul_gain(e, p->observer_g2), p->velocity_counts_limit_qv, sat);
    ctl->observer_v_qv = v_qv;
    return flexctl_sat32(flexctl_mul_gain(v_qv, p->rad_per_count_v), sat);
}

/* ---- The full-state cost (observer.py; fixed_controller.py _observe, _full_state_cost_terms,
 * _cost_derivative_qs, _fill_inputs): active when params->full_state.count != 0. ---- */

static int32_t weighted_square_qs(int32_t x_qs, fixed_gain_t c, unsigned frac_bits, uint32_t *sat);

static void full_state_clear(flexctl_t *ctl)
{
    uint32_t i;
    for (i = 0u; i < FLEXCTL_MAX_STATES; ++i) {
        ctl->state_z_qs[i] = 0;
    }
    ctl->state_shift_qs = 0;
    ctl->state_desired_prev = 0;
    ctl->state_first = 1u;
}

/* The observer step on y = [hub - desired (rad Q.S), offset-removed strains (counts)] and tau_prev (N*m Q.S); a
 * gauge at its ADC rail (int16 -32768 or 32767: no measurement) selects the encoder-only correction. */
FLEXCTL_OUT_OF_LINE void full_state_observe(flexctl_t *ctl, const flexctl_measurement_t *m)
{
    const flexctl_params_t *p = ctl->params;
    const flexctl_state_params_t *fs = &p->full_state;
    uint32_t *sat = &ctl->sat;
    int32_t next[FLEXCTL_MAX_STATES];
    int32_t strains[FLEXCTL_MAX_GAUGES];
    const int64_t delta = (ctl->state_first != 0u) ? 0 : ((int64_t)m->setpoint_counts - ctl->state_desired_prev);
    const int32_t delta_qs = flexctl_sat32(flexctl_mul_gain(delta, p->rad_per_count), sat);
    const int32_t hub_error_qs = flexctl_sat32(flexctl_mul_gain((int64_t)m->encoder_counts - m->setpoint_counts, p->rad_per_count), sat);
    uint32_t i;
    uint32_t j;
    uint32_t gauges = p->gauge_count;
    const fixed_gain_t (*f)[FLEXCTL_MAX_STATES] = fs->f;
    const fixed_gain_t *g = fs->g;
    const fixed_gain_t *l_hub = fs->l_hub;
    ctl->state_desired_prev = m->setpoint_counts;
    ctl->state_first = 0u;
    for (i = 0u; i < p->gauge_count; ++i) {
        strains[i] = (int32_t)m->strain_adc[i] - p->strain_offset_counts[i];
        if ((m->strain_adc[i] == INT16_MIN) || (m->strain_adc[i] == INT16_MAX)) {
            gauges = 0u;
        }
    }
    if (gauges == 0u) {
        f = fs->f_enc;
        g = fs->g_enc;
        l_hub = fs->l_enc;
    }
    ctl->state_shift_qs = delta_qs;
    ctl->state_z_qs[0] = flexctl_sat32((int64_t)ctl->state_z_qs[0] - delta_qs, sat);
    for (i = 0u; i < fs->count; ++i) {
        int64_t acc = 0;
        for (j = 0u; j < fs->count; ++j) {
            acc = flexctl_add64_sat(acc, flexctl_mul_gain(ctl->state_z_qs[j], f[i][j]), sat);
        }
        acc = flexctl_add64_sat(acc, flexctl_mul_gain(ctl->tau_prev_qs, g[i]), sat);
        acc = flexctl_add64_sat(acc, flexctl_mul_gain(hub_error_qs, l_hub[i]), sat);
        for (j = 0u; j < gauges; ++j) {
            acc = flexctl_add64_sat(acc, flexctl_mul_gain(strains[j], fs->l_strain[i][j]), sat);
        }
        next[i] = flexctl_sat32(acc, sat);
    }
    for (i = 0u; i < fs->count; ++i) {
        ctl->state_z_qs[i] = next[i];
    }
}

/* The state terms sum 0.5 W_i z_i^2 (saturating sum; in cost_tip_qs) and 0.5 R tau_prev^2, Q.S. */
FLEXCTL_OUT_OF_LINE void full_state_cost_terms(flexctl_t *ctl)
{
    const flexctl_params_t *p = ctl->params;
    const flexctl_state_params_t *fs = &p->full_state;
    int32_t total = 0;
    uint32_t i;
    for (i = 0u; i < fs->count; ++i) {
        total = flexctl_sat32((int64_t)total + weighted_square_qs(ctl->state_z_qs[i], fs->half_w[i], p->signal_frac_bits, &ctl->sat),
                              &ctl->sat);
    }
    ctl->cost_tip_qs = total;
    ctl->cost_torque_qs = weighted_square_qs(ctl->tau_prev_qs, ctl->gains.half_r, p->signal_frac_bits, &ctl->sat);
    ctl->cost_velocity_qs = 0;
    ctl->cost_strain_rate_qs = 0;
}

/* dJ/dtau = R tau_prev + sum_i (W_i b_i) z_i + (W_0 b_0) shift, Q.S (saturating int64 sum in that order, then
 * int32): the estimate against the reference tau_prev was computed for (observer.py). */
FLEXCTL_OUT_OF_LINE int32_t full_state_dj(flexctl_t *ctl)
{
    const flexctl_state_params_t *fs = &ctl->params->full_state;
    int64_t dj = flexctl_mul_gain(ctl->tau_prev_qs, ctl->gains.grad_tau);
    uint32_t i;
    for (i = 0u; i < fs->count; ++i) {
        dj = flexctl_add64_sat(dj, flexctl_mul_gain(ctl->state_z_qs[i], fs->grad[i]), &ctl->sat);
    }
    dj = flexctl_add64_sat(dj, flexctl_mul_gain(ctl->state_shift_qs, fs->grad[0]), &ctl->sat);
    return flexctl_sat32(dj, &ctl->sat);
}

/* The states as inputs 0..n-1 (Q15, saturated and counted); returns n. */
FLEXCTL_OUT_OF_LINE uint32_t full_state_inputs(flexctl_t *ctl)
{
    const flexctl_state_params_t *fs = &ctl->params->full_state;
    uint32_t i;
    for (i = 0u; i < fs->count; ++i) {
        ctl->x_q15[i] = flexctl_sat16(flexctl_mul_gain(ctl->state_z_qs[i], fs->inputs[i]), &ctl->sat);
    }
    return fs->count;
}
/* ---- end of the full-state cost ---- */

/* Steps 1-3: tip error, cost error and hub velocity (Q.S); strain of gauge 0 and its difference
 * [counts]; with the extended cost the normalised strain rate (Q.S). */
static void front_end(flexctl_t *ctl, const flexctl_measurement_t *m, int32_t *strain0, int32_t *strain_diff)
{
    const flexctl_params_t *p = ctl->params;
    int64_t e;
    const int32_t s0 = (int32_t)m->strain_adc[0] - p->strain_offset_counts[0];

    if (p->tip_from_truth != 0u) {
        e = flexctl_mul_gain((int64_t)m->setpoint_counts - m->tip_truth_counts, p->rad_per_count);
    } else {
        int64_t correction = 0;
        uint32_t i;
        for (i = 0u; i < p->gauge_count; ++i) {
            correction += flexctl_mul_gain((int64_t)m->strain_adc[i] - p->strain_offset_counts[i], p->tip_gain[i]);
        }
        e = flexctl_mul_gain((int64_t)m->setpoint_counts - m->encoder_counts, p->rad_per_count) - correction;
    }
    ctl->e_tip_qs = flexctl_sat32(e, &ctl->sat);
    if (ctl->first_sample != 0u) {
        /* First sample: Tustin state y/T (a constant angle gives v = 0), observer at y with v = 0,
         * previous = this one. */
        ctl->tustin_x_qv = (int64_t)p->inv_period_qv * m->encoder_counts;
        ctl->observer_p_qp = (int64_t)m->encoder_counts * ((int64_t)1 << FLEXCTL_OBSERVER_POSITION_FRAC_BITS);
        ctl->observer_v_qv = 0;
        ctl->encoder_prev = m->encoder_counts;
        ctl->strain0_prev = s0;
        ctl->first_sample = 0u;
    }
    *strain_diff = s0 - ctl->strain0_prev;
    *strain0 = s0;
    ctl->strain0_prev = s0;
    if (p->velocity_estimator == FLEXCTL_VELOCITY_TUSTIN) {
        ctl->v_hub_qs = tustin(ctl, m->encoder_counts);
    } else if (p->velocity_estimator == FLEXCTL_VELOCITY_FILTERED) {
        ctl->v_hub_qs = filtered(ctl, m->encoder_counts);
    } else {
        ctl->v_hub_qs = observer(ctl, m->encoder_counts);
    }
    ctl->encoder_prev = m->encoder_counts;
    if (p->full_state.count != 0u) {
        full_state_observe(ctl, m);
    } else if (p->extended_cost != 0u) {
        const int32_t e_hub = flexctl_sat32(flexctl_mul_gain((int64_t)m->setpoint_counts - m->encoder_counts, p->rad_per_count), &ctl->sat);
        ctl->e_cost_qs = flexctl_sat32(flexctl_mul_gain(ctl->e_tip_qs, ctl->gains.blend_tip) + flexctl_mul_gain(e_hub, ctl->gains.blend_hub), &ctl->sat);
        ctl->strain_rate_n_qs = flexctl_sat32(flexctl_mul_gain(*strain_diff, p->strain_rate_norm), &ctl->sat);
    } else {
        ctl->e_cost_qs = ctl->e_tip_qs;
        ctl->strain_rate_n_qs = 0;
    }
}

/* |encoder| [counts], |v_hub| [Q.S] or any |strain| [counts] beyond the motion envelope. */
static int outside_envelope(const flexctl_t *ctl, const flexctl_measurement_t *m)
{
    const flexctl_params_t *p = ctl->params;
    const int64_t enc = m->encoder_counts;
    const int64_t v = ctl->v_hub_qs;
    uint32_t i;
    if ((((enc < 0) ? -enc : enc) > p->envelope_counts) || (((v < 0) ? -v : v) > p->envelope_velocity_qs)) {
        return 1;
    }
    for (i = 0u; i < p->gauge_count; ++i) {
        const int32_t strain = (int32_t)m->strain_adc[i] - p->strain_offset_counts[i];
        if (((strain < 0) ? -strain : strain) > p->envelope_strain_counts) {
            return 1;
        }
    }
    return 0;
}

/* c * x^2 of a Q.S int32 in Q.S: (c x) saturated to int32, times x in int64, rounded. */
static int32_t weighted_square_qs(int32_t x_qs, fixed_gain_t c, unsigned frac_bits, uint32_t *sat)
{
    const int32_t cx = flexctl_sat32(flexctl_mul_gain(x_qs, c), sat);
    return flexctl_sat32(flexctl_rshift_round((int64_t)cx * x_qs, frac_bits), sat);
}

/* Cost terms 0.5 Q e^2, 0.5 R tau_prev^2, 0.5 S v^2 (extended: 0.5 W sdot_n^2) in Q.S (telemetry). */
static void cost_terms(flexctl_t *ctl)
{
    const flexctl_params_t *p = ctl->params;
    if (p->full_state.count != 0u) {
        full_state_cost_terms(ctl);
    } else {
        ctl->cost_tip_qs = weighted_square_qs(ctl->e_cost_qs, ctl->gains.half_q, p->signal_frac_bits, &ctl->sat);
        ctl->cost_torque_qs = weighted_square_qs(ctl->tau_prev_qs, ctl->gains.half_r, p->signal_frac_bits, &ctl->sat);
        ctl->cost_velocity_qs = weighted_square_qs(ctl->v_hub_qs, ctl->gains.half_s, p->signal_frac_bits, &ctl->sat);
        ctl->cost_strain_rate_qs =
            p->extended_cost ? weighted_square_qs(ctl->strain_rate_n_qs, ctl->gains.half_w, p->signal_frac_bits, &ctl->sat) : 0;
    }
}

/* The clamp of descend: master m to +-master_limit_qm (counted), off the hot loop. */
static int64_t clamp_master(flexctl_t *ctl, int64_t m)
{
    return flexctl_sat_abs(m, ctl->params->master_limit_qm, &ctl->sat);
}

#define STEP_SPLIT ((int64_t)1 << 16)
#define STEP_LOW_HALF ((int64_t)1 << 15)
#define STEP_A_LIMIT ((int64_t)1 << 30)
#define STEP_ROUND ((int32_t)1 << (Q15_SHIFT - 1u))

/* One neuron (fixed_controller.py _descend): master[k] -= flexctl_rshift_round(step * inputs[k], 15) for
 * k < n, then the bias master[n] -= step (its input is exactly 1.0); each clamped to
 * +-master_limit (counted) and forward[k] = flexctl_rshift_round(master[k], M - W).
 * - The rounding shifts are written (x + half) >> s, equal to flexctl_rshift_round wherever the sum
 *   cannot overflow, which the bounds guarantee: |step| <= 2^47 (update_limit) so
 *   |step * x| <= 2^62, and |master| <= INT32_MAX << (M - W) < 2^62.
 * - The clamp is tested on the high word first: |m_hi| < (limit >> 32) - 1 (|m_hi| taken as
 *   ~m_hi = |m_hi| - 1 for a negative m_hi, GCC's m_hi ^ (m_hi >> 31)) puts m strictly inside +-limit;
 *   only a master near the limit takes the exact test (clamp_master).
 * - The clamp keeps the forward weight inside int32 (no second saturation), and M - W is
 *   0..31 (config.py), so it is the low word of the shift: lo >> s | hi << (32 - s), the
 *   second shift written as a multiply by 2^(32 - s) mod 2^32 (0 for s = 0: no shift by 32). */
/* The weight update's assembly kernel (descend_run) on ARMv7E-M with GCC; -DFLEXCTL_REFERENCE: the C reference only. */
#if defined(__ARM_ARCH_7EM__) && defined(__GNUC__) && !defined(FLEXCTL_REFERENCE)
#define FLEXCTL_DESCEND_DSP 1
#endif

/* The constants of descend, set once per learning step (descend_constants); a2 and b per neuron. The first seven are
 * descend_run's, in this order (one LDM). */
typedef struct {
    int32_t a2;        /* -2 a, step = a 2^16 + b (descend_run) */
    int32_t b;         /* b in [-2^15, 2^15) */
    uint32_t half;     /* 2^(M - W) / 2 (0 for M = W) */
    uint32_t shift;    /* M - W, 0..31 */
    uint32_t up_shift; /* 32 - (M - W): LSL by a register of 32 gives 0 */
    int32_t quick;     /* (master_limit_qm >> 32) - 1: the clamp's high-word test */
    int32_t round;     /* 2^14 */
    uint32_t up;       /* 2^(32 - (M - W)) mod 2^32 */
} descend_k_t;

#ifdef FLEXCTL_DESCEND_DSP
static void descend_constants(const flexctl_params_t *p, descend_k_t *k)
{
    const unsigned shift = p->master_shift;
    k->a2 = 0;
    k->b = 0;
    k->half = ((uint32_t)1 << shift) >> 1;
    k->shift = shift;
    k->up_shift = 32u - shift;
    k->quick = (int32_t)(p->master_limit_qm >> 32) - 1;
    k->round = STEP_ROUND;
    k->up = (uint32_t)((uint64_t)1 << (32u - shift));
}
#endif

/* One master of descend, the reference: m -= rshift_round(step x, 15), clamped (counted), its forward weight. */
FLEXCTL_HOT_INLINE void descend_one(flexctl_t *ctl, int64_t *mp, int32_t *wp, int32_t x, int64_t step_qm, int32_t quick,
                                    unsigned shift, uint32_t half, uint32_t up)
{
    int64_t m = *mp - ((step_qm * x + ((int64_t)1 << (Q15_SHIFT - 1u))) >> Q15_SHIFT);
    const int32_t m_hi = (int32_t)(m >> 32);
    if (((m_hi < 0) ? ~m_hi : m_hi) >= quick) {
        m = clamp_master(ctl, m);
    }
    *mp = m;
    *wp = forward_of(m, shift, half, up);
}

#ifdef FLEXCTL_DESCEND_DSP
/* descend on ARMv7E-M: masters m[0..n) with inputs x[0..n), then the bias m[n] (input 1.0), stopping before the
 * first master that needs the exact clamp; returns how many were updated (n + 1: all). Per master, with
 * step = a 2^16 + b (k->a2 = -2 a, k->b = b):
 *   m += a2 x (SMLAL); m -= (b x + 2^14) >> 15 (SMLABB, then a 64-bit subtract of the sign-extended value),
 * which is m - rshift_round(step x, 15) exactly (2^16 a x is a multiple of 2^15; |b x| <= 2^30); the bias is
 * m + a2 2^15 - b = m - step. Then the clamp's high-word test (descend_one's), m stored, and the forward weight
 * (m + half) >> shift as a low word stored: 21 cycles a master on the M4 (four per iteration) against 31 for GCC's code of
 * the reference loop (descend_one), which the host, the M0+ and -DFLEXCTL_REFERENCE builds run.
 * AAPCS: r0 m, r1 forward, r2 x, r3 k, [sp] n (n mod 4 single steps, then four per iteration). */
#define ASM_ARG __attribute__((unused)) /* read by the assembly only */
/* One master: x, m loaded; m updated; the quick clamp test (to 2f: stop); m and its forward weight stored. (Immediates
 * without '#', which unified syntax allows: cppcheck's MISRA addon reads a '#' in a macro as the # operator.) */
#define DESCEND_RUN_STEP \
    "ldrsh r3, [r2], 2\n\t" \
    "ldr r10, [r0]\n\t" \
    "ldr r11, [r0, 4]\n\t" \
    "smlal r10, r11, r4, r3\n\t" \
    "smlabb r3, r5, r3, lr\n\t" \
    "subs r10, r10, r3, asr 15\n\t" \
    "sbc r11, r11, r3, asr 31\n\t" \
    "eor r3, r11, r11, asr 31\n\t" \
    "cmp r3, r9\n\t" \
    "bge 2f\n\t" \
    "str r11, [r0, 4]\n\t" \
    "str r10, [r0], 8\n\t" \
    "adds r10, r10, r6\n\t" \
    "adc r11, r11, 0\n\t" \
    "lsr r10, r10, r7\n\t" \
    "lsl r11, r11, r8\n\t" \
    "orr r10, r10, r11\n\t" \
    "str r10, [r1], 4\n\t"
__attribute__((naked, noinline)) static uint32_t descend_run(ASM_ARG int64_t *m, ASM_ARG int32_t *forward, ASM_ARG const int16_t *x,
                                                              ASM_ARG const descend_k_t *k, ASM_ARG uint32_t n)
{
    __asm__ volatile(
        "push {r3-r11, lr}\n\t"           /* [sp]: the end of the single steps */
        "ldr r12, [sp, #40]\n\t"          /* n */
        "ldm r3, {r4-r9, lr}\n\t"         /* a2, b, half, shift, up_shift, quick, round */
        "and r10, r12, #3\n\t"
        "add r12, r2, r12, lsl #1\n\t"    /* x end */
        "add r10, r2, r10, lsl #1\n\t"    /* n mod 4 single steps first, then four per iteration */
        "str r10, [sp]\n\t"
        "cmp r2, r10\n\t"
        "beq 4f\n\t"
        "1:\n\t"
        DESCEND_RUN_STEP
        "ldr r10, [sp]\n\t"
        "cmp r2, r10\n\t"
        "bne 1b\n\t"
        "4:\n\t"
        "cmp r2, r12\n\t"
        "beq 5f\n\t"
        "6:\n\t"
        DESCEND_RUN_STEP DESCEND_RUN_STEP DESCEND_RUN_STEP DESCEND_RUN_STEP
        "cmp r2, r12\n\t"
        "bne 6b\n\t"
        "5:\n\t"                           /* the bias */
        "mov r3, #32768\n\t"
        "ldr r10, [r0]\n\t"
        "ldr r11, [r0, #4]\n\t"
        "smlal r10, r11, r4, r3\n\t"
        "subs r10, r10, r5\n\t"
        "sbc r11, r11, r5, asr #31\n\t"
        "eor r3, r11, r11, asr #31\n\t"
        "cmp r3, r9\n\t"
        "bge 3f\n\t"
        "str r10, [r0]\n\t"
        "str r11, [r0, #4]\n\t"
        "adds r10, r10, r6\n\t"
        "adc r11, r11, #0\n\t"
        "lsr r10, r10, r7\n\t"
        "lsl r11, r11, r8\n\t"
        "orr r10, r10, r11\n\t"
        "str r10, [r1]\n\t"
        "ldr r0, [sp, #40]\n\t"
        "add r0, r0, #1\n\t"
        "pop {r3-r11, pc}\n\t"
        "2:\n\t"
        "sub r2, r2, #2\n\t"              /* back to the master that needs the clamp */
        "3:\n\t"
        "sub r3, r12, r2\n\t"             /* bytes of x left */
        "ldr r0, [sp, #40]\n\t"
        "sub r0, r0, r3, lsr #1\n\t"
        "pop {r3-r11, pc}\n\t");
}
#endif

#ifdef FLEXCTL_DESCEND_DSP
/* descend from master `done` on (off the hot path): the reference (descend_one) for each master, or with `fast` (k's
 * a2 and b set) for the master descend_run stopped before (near the limit) and descend_run again for the rest; then
 * the bias unless descend_run did it. */
FLEXCTL_OUT_OF_LINE void descend_rest(flexctl_t *ctl, int64_t *master, int32_t *forward, const int16_t *inputs, uint32_t n,
                                      int64_t step_qm, const descend_k_t *k, uint32_t done, uint8_t fast)
{
    uint32_t i = done;
    while (i < n) {
        descend_one(ctl, &master[i], &forward[i], inputs[i], step_qm, k->quick, k->shift, k->half, k->up);
        ++i;
        if (fast != 0u) {
            i += descend_run(&master[i], &forward[i], &inputs[i], k, n - i);
        }
    }
    if (i == n) { /* the bias */
        const int64_t m = clamp_master(ctl, master[n] - step_qm);
        master[n] = m;
        forward[n] = forward_of(m, k->shift, k->half, k->up);
    }
}
#endif

/* One neuron (see the comment above): masters[0..n) and the bias masters[n], forward likewise. ARMv7E-M: descend_run,
 * with descend_rest after it when it stopped early or for |step| >= 2^46; elsewhere the reference loop. */
FLEXCTL_HOT_INLINE void descend(flexctl_t *ctl, int64_t *master, int32_t *forward, const int16_t *inputs, uint32_t n, int64_t step_qm,
                                descend_k_t *k)
{
#ifdef FLEXCTL_DESCEND_DSP
    uint32_t done = 0u;
    uint8_t fast = 0u;
    const int64_t a = (step_qm + STEP_LOW_HALF) >> 16;
    if ((a > -STEP_A_LIMIT) && (a <= STEP_A_LIMIT)) { /* -2 a fits int32 (|step| < 2^46) */
        k->a2 = (int32_t)(-2 * a);
        k->b = (int32_t)(step_qm - (a * STEP_SPLIT));
        done = descend_run(master, forward, inputs, k, n);
        fast = 1u;
    }
    if (done <= n) {
        descend_rest(ctl, master, forward, inputs, n, step_qm, k, done, fast);
    }
#else
    const flexctl_params_t *p = ctl->params; /* the constants from the parameters: no descend_k_t on the stack (M0+) */
    const unsigned shift = p->master_shift;
    const uint32_t half = ((uint32_t)1 << shift) >> 1;
    const uint32_t up = (uint32_t)((uint64_t)1 << (32u - shift));
    const int32_t quick = (int32_t)(p->master_limit_qm >> 32) - 1;
    const int16_t *x = inputs;
    const int16_t *const x_end = &inputs[n];
    int64_t *mp = master;
    int32_t *wp = forward;
    int64_t m;
    (void)k;
    while (x != x_end) {
        descend_one(ctl, mp, wp, *x, step_qm, quick, shift, half, up);
        ++mp;
        ++wp;
        ++x;
    }
    m = clamp_master(ctl, *mp - step_qm);
    *mp = m;
    *wp = forward_of(m, shift, half, up);
#endif
}

/* Step 4: Eq. 9 output error, deltas with the old W2, master updates, forward re-derived. Out of line on the M0+ (as
 * forward): its frame is then not added to the supervisor's fallback chain below flexctl_step (the 512-byte stack). */
FLEXCTL_OUT_OF_LINE_ON_M0 void learn(flexctl_t *ctl)
{
    const flexctl_params_t *p = ctl->params;
    uint32_t *sat = &ctl->sat;
    const uint32_t h = p->hidden_units;
    int32_t d_hidden_qs[FLEXCTL_MAX_HIDDEN];
    int32_t scaled;
    int32_t d_o;
    int64_t step_o;
#ifdef FLEXCTL_DESCEND_DSP
    descend_k_t k_constants;
    descend_k_t *const k = &k_constants;
#else
    descend_k_t *const k = NULL; /* the reference loop takes its constants from the parameters */
#endif
    uint32_t j;

    if (p->full_state.count != 0u) {
        ctl->dj_dtau_qs = full_state_dj(ctl);
    } else {
        int64_t dj = flexctl_add64_sat(flexctl_mul_gain(ctl->e_cost_qs, ctl->gains.grad_e), flexctl_mul_gain(ctl->tau_prev_qs, ctl->gains.grad_tau), sat);
        dj = flexctl_add64_sat(dj, flexctl_mul_gain(ctl->v_hub_qs, ctl->gains.grad_v), sat);
        if (p->extended_cost != 0u) {
            dj = flexctl_add64_sat(dj, flexctl_mul_gain(ctl->strain_rate_n_qs, ctl->gains.grad_w), sat);
        }
        ctl->dj_dtau_qs = flexctl_sat32(dj, sat);
    }
    scaled = flexctl_sat32(flexctl_mul_gain(ctl->dj_dtau_qs, p->delta_limit), sat);
    d_o = flexctl_sat32(flexctl_rshift_round((int64_t)scaled * flexctl_dtanh_q15(ctl->o_q15), Q15_SHIFT), sat);
    for (j = 0u; j < h; ++j) {
        const int32_t back = flexctl_sat32(flexctl_rshift_round_var((int64_t)d_o * ctl->w_output_qw[j], p->weight_frac_bits), sat);
        d_hidden_qs[j] = flexctl_sat32(flexctl_rshift_round((int64_t)back * flexctl_dtanh_q15(ctl->h_q15[j]), Q15_SHIFT), sat);
    }
    step_o = flexctl_sat_abs(flexctl_mul_gain(d_o, ctl->gains.learning_rate), p->update_limit_qm, sat);
#ifdef FLEXCTL_DESCEND_DSP
    descend_constants(p, k);
#endif
    descend(ctl, ctl->master.output_qm, ctl->w_output_qw, ctl->h_q15, h, step_o, k);
    for (j = 0u; j < h; ++j) {
        const int64_t step_h = flexctl_sat_abs(flexctl_mul_gain(d_hidden_qs[j], ctl->gains.learning_rate), p->update_limit_qm, sat);
        const uint32_t row = j * COLUMNS;
        descend(ctl, &ctl->master.hidden_qm[row], &ctl->w_hidden_qw[row], ctl->x_q15, FLEXCTL_INPUTS, step_h, k);
    }
    seal_weights(ctl);
    ctl->learn_steps += 1u;
}

/* Step 5: the nine Q15 inputs; clips of the scaled signals count as saturations. With the full-state
 * cost the observer's n states take inputs 0..n-1 (those signals are not formed). */
static void fill_inputs(flexctl_t *ctl, const flexctl_measurement_t *m, int32_t strain0, int32_t strain_diff)
{
    const flexctl_params_t *p = ctl->params;
    uint32_t *sat = &ctl->sat;
    int16_t *x = ctl->x_q15;
    const uint32_t n = full_state_inputs(ctl);
    if (n < 2u) { /* sin and cos of one phase (flexctl_sin_q15, flexctl_cos_q15 without the second phase) */
        const uint32_t phase = flexctl_trig_phase(&p->trig, m->setpoint_counts);
        if (n < 1u) {
            x[0] = flexctl_sin_phase_q15(phase);
        }
        x[1] = flexctl_sin_phase_q15(phase + TRIG_QUARTER_TURN);
    }
    if (n < 4u) {
        const uint32_t phase = flexctl_trig_phase(&p->trig, m->encoder_counts);
        if (n < 3u) {
            x[2] = flexctl_sin_phase_q15(phase);
        }
        x[3] = flexctl_sin_phase_q15(phase + TRIG_QUARTER_TURN);
    }
    if (n < 5u) {
        x[4] = flexctl_sat16(flexctl_mul_gain(ctl->v_hub_qs, p->in_velocity), sat);
    }
    if (n < 6u) {
        x[5] = flexctl_sat16(flexctl_mul_gain(strain0, p->in_strain), sat);
    }
    if (n < 7u) {
        x[6] = flexctl_sat16(flexctl_mul_gain(strain_diff, p->in_strain_rate), sat);
    }
    if (n < 8u) {
        x[7] = flexctl_sat16(flexctl_mul_gain(ctl->e_tip_qs, p->in_error), sat);
    }
    x[8] = ctl->torque_prev_q15;
}

/* Dot product of n int32 weights and Q15 activations plus the bias weight (input 1.0 = 2^15),
 * in int64. A plain sum: |w x| < 2^46 and at most 33 terms, so it stays below 2^52
 * (docs/fixed-point.md, accumulator widths) and mac64 would never saturate on it. */
static int64_t dot_q15(const int32_t *w, const int16_t *x, uint32_t n, int32_t bias)
{
    const int32_t *wp = w;
    const int16_t *xp = x;
    const int32_t *const w_end = &w[n];
    int64_t acc = (int64_t)bias * ((int64_t)1 << Q15_SHIFT);
    FLEXCTL_UNROLL
    while (wp != w_end) {
        acc += (int64_t)*wp * *xp;
        ++wp;
        ++xp;
    }
    return acc;
}

/* Step 6: int32 Q.W weights x Q15 activations -> int64 Q(W+15) -> Q.P -> tanh table. Out of line on the M0+: see learn. */
FLEXCTL_OUT_OF_LINE_ON_M0 void forward(flexctl_t *ctl)
{
    const flexctl_params_t *p = ctl->params;
    uint32_t *sat = &ctl->sat;
    const uint32_t h = p->hidden_units;
    const int32_t *w = ctl->w_hidden_qw;
    const int32_t *wo = ctl->w_output_qw;
    int64_t acc;
    uint32_t j;

    for (j = 0u; j < h; ++j) {
        acc = dot_q15(w, ctl->x_q15, FLEXCTL_INPUTS, w[FLEXCTL_INPUTS]);
        ctl->h_q15[j] = flexctl_tanh_q15(&p->tanh, flexctl_sat32(flexctl_rshift_round_var(acc, p->preact_shift), sat));
        w = &w[FLEXCTL_COLUMNS];
    }
    acc = dot_q15(wo, ctl->h_q15, h, wo[h]);
    ctl->o_q15 = flexctl_sat16(flexctl_rshift_round(flexctl_tanh_q30(&p->tanh, flexctl_sat32(flexctl_rshift_round(acc, p->preact_shift), sat)),
                                    TABLE_FRAC_BITS - Q15_SHIFT),
                       &ctl->clamp);
}

/* Step 7 with the friction feed-forward on: learned torque + feed-forward at v_hub, e_hub = setpoint -
 * encoder and tip - hub = e_hub - e_tip (rad Q.S, clamped uncounted), saturated after the sum (*clipped);
 * else the learned torque. */
static int16_t compensate_friction(const flexctl_t *ctl, const flexctl_measurement_t *m, int16_t learned_q15, uint8_t *clipped)
{
    const flexctl_params_t *p = ctl->params;
    int16_t q15 = learned_q15;
    if (ctl->friction_enabled != 0u) {
        const int32_t e_hub = flexctl_sat32(flexctl_mul_gain((int64_t)m->setpoint_counts - m->encoder_counts, p->rad_per_count), NULL);
        const int32_t deflection = flexctl_sat32((int64_t)e_hub - ctl->e_tip_qs, NULL);
        q15 = flexctl_friction_add_q15(learned_q15,
                                       flexctl_friction_feedforward_q15(&p->friction, ctl->v_hub_qs, e_hub, learned_q15, deflection),
                                       clipped);
    }
    return q15;
}

int flexctl_init(flexctl_t *ctl, const flexctl_params_t *params, const flexctl_weights_t *weights)
{
    uint32_t k;
    if ((params->hidden_units < 1u) || (params->hidden_units > (uint32_t)FLEXCTL_MAX_HIDDEN) || (params->gauge_count < 1u) ||
        (params->gauge_count > FLEXCTL_MAX_GAUGES)) {
        return FLEXCTL_ERR_PARAMS;
    }
    ctl->params = params;
    ctl->initial_weights = weights;
    ctl->gains.half_q = params->half_q;
    ctl->gains.half_r = params->half_r;
    ctl->gains.half_s = params->half_s;
    ctl->gains.grad_e = params->grad_e;
    ctl->gains.grad_tau = params->grad_tau;
    ctl->gains.grad_v = params->grad_v;
    ctl->gains.learning_rate = params->learning_rate;
    ctl->gains.blend_tip = params->blend_tip;
    ctl->gains.blend_hub = params->blend_hub;
    ctl->gains.half_w = params->half_w;
    ctl->gains.grad_w = params->grad_w;
    for (k = 0u; k < (uint32_t)FLEXCTL_INPUTS; ++k) {
        ctl->x_q15[k] = 0;
    }
    for (k = 0u; k < (uint32_t)FLEXCTL_MAX_HIDDEN; ++k) {
        ctl->h_q15[k] = 0;
    }
    ctl->e_tip_qs = 0;
    ctl->e_cost_qs = 0;
    ctl->strain_rate_n_qs = 0;
    ctl->dj_dtau_qs = 0;
    ctl->cost_tip_qs = 0;
    ctl->cost_torque_qs = 0;
    ctl->cost_velocity_qs = 0;
    ctl->cost_strain_rate_qs = 0;
    ctl->learning_enabled = (params->learning_enabled != 0u) ? 1u : 0u;
    ctl->friction_enabled = (params->friction.enabled != 0u) ? 1u : 0u;
    ctl->state = FLEXCTL_STATE_INIT;
    ctl->fault_code = FLEXCTL_FAULT_NONE;
    ctl->learn_steps = 0u;
    ctl->torque_clamps = 0u;
    ctl->saturations = 0u;
    ctl->sensor_timeouts = 0u;
    ctl->faults = 0u;
    ctl->sat = 0u;
    ctl->clamp = 0u;
    ctl->weight_crc32 = 0u;
    ctl->forward_crc_reg = 0u;
    ctl->master_crc_reg = CRC32_INIT; /* neither register matches the zero weights until a restore seals them */
    flexctl_crc32_shift_init(&ctl->master_shift, 2u * ((params->hidden_units * COLUMNS) + params->hidden_units + 1u));
    for (k = 0u; k < ((uint32_t)FLEXCTL_MAX_HIDDEN * COLUMNS); ++k) {
        ctl->w_hidden_qw[k] = 0;
        ctl->master.hidden_qm[k] = 0;
    }
    for (k = 0u; k < ((uint32_t)FLEXCTL_MAX_HIDDEN + 1u); ++k) {
        ctl->w_output_qw[k] = 0;
        ctl->master.output_qm[k] = 0;
    }
    clear_estimators(ctl);
    clear_history(ctl);
    flexctl_supervisor_clear(ctl);
    return flexctl_restore_weights(ctl, weights);
}

void flexctl_step(flexctl_t *ctl, const flexctl_measurement_t *m, flexctl_command_t *cmd)
{
    int32_t strain0;
    int32_t strain_diff;
    int16_t q15 = 0;
    int16_t learned_q15 = 0;
    uint8_t run;

    if (ctl->state != FLEXCTL_STATE_FAULT) {
        const uint8_t learns = ((ctl->state == FLEXCTL_STATE_RUN) && (ctl->prev_ran != 0u) && (ctl->learning_enabled != 0u)) ? 1u : 0u;
        if (weights_intact(ctl, learns) == 0u) {
            fault(ctl, FLEXCTL_FAULT_WEIGHT_CHECKSUM);
        }
    }
    front_end(ctl, m, &strain0, &strain_diff);
    if (outside_envelope(ctl, m) != 0) {
        fault(ctl, FLEXCTL_FAULT_ENVELOPE);
    }
    cost_terms(ctl);
    run = (uint8_t)(ctl->state == FLEXCTL_STATE_RUN); /* not "? 1u : 0u": GCC's code differs (docs/misra.md) */
    if ((run != 0u) && (ctl->prev_ran != 0u) && (ctl->learning_enabled != 0u)) {
        learn(ctl);
        flexctl_supervisor_after_learn(ctl);
    }
    fill_inputs(ctl, m, strain0, strain_diff);
    forward(ctl);
    if (run != 0u) {
        uint8_t clipped = 0u;
        learned_q15 = (ctl->supervisor.law_active != 0u) ? flexctl_supervisor_law_q15(ctl, strain_diff) : ctl->o_q15;
        q15 = compensate_friction(ctl, m, learned_q15, &clipped);
        if ((ctl->clamp != 0u) || (clipped != 0u)) {
            ctl->torque_clamps = bump(ctl->torque_clamps);
        }
    }
    ctl->clamp = 0u;
    ctl->torque_prev_q15 = learned_q15;
    ctl->tau_prev_qs = flexctl_sat32(flexctl_mul_gain(learned_q15, ctl->params->torque_nm), &ctl->sat);
    ctl->prev_ran = run;
    if (ctl->sat != 0u) {
        ctl->saturations = (ctl->saturations > (COUNTER_MAX - ctl->sat)) ? COUNTER_MAX : (ctl->saturations + ctl->sat);
        ctl->sat = 0u;
    }
    cmd->torque_q15 = q15;
    cmd->state = ctl->state;
}

void flexctl_arm(flexctl_t *ctl)
{
    if (ctl->state == FLEXCTL_STATE_INIT) {
        ctl->state = FLEXCTL_STATE_READY;
    }
}

void flexctl_enable(flexctl_t *ctl)
{
    if ((ctl->state == FLEXCTL_STATE_INIT) || (ctl->state == FLEXCTL_STATE_READY)) {
        ctl->state = FLEXCTL_STATE_RUN;
    }
}

void flexctl_disable(flexctl_t *ctl)
{
    if (ctl->state == FLEXCTL_STATE_RUN) {
        ctl->state = FLEXCTL_STATE_READY;
    }
}

void flexctl_reset(flexctl_t *ctl)
{
    ctl->state = FLEXCTL_STATE_READY;
    ctl->fault_code = FLEXCTL_FAULT_NONE;
    clear_estimators(ctl);
    clear_history(ctl);
}

void flexctl_sensor_timeout(flexctl_t *ctl)
{
    ctl->sensor_timeouts = bump(ctl->sensor_timeouts);
    fault(ctl, FLEXCTL_FAULT_SENSOR_TIMEOUT);
}

void flexctl_set_learning(flexctl_t *ctl, int enabled)
{
    ctl->learning_enabled = (enabled != 0) ? 1u : 0u;
    if (enabled != 0) {
        flexctl_supervisor_resume(ctl);
    }
}

int flexctl_set_friction(flexctl_t *ctl, int enabled)
{
    int rc = FLEXCTL_ERR_STATE;
    if ((ctl->state == FLEXCTL_STATE_INIT) || (ctl->state == FLEXCTL_STATE_READY)) {
        ctl->friction_enabled = (enabled != 0) ? 1u : 0u;
        rc = FLEXCTL_OK;
    }
    return rc;
}

void flexctl_save_weights(const flexctl_t *ctl, flexctl_weights_t *out)
{
    *out = ctl->master;
}

int flexctl_restore_weights(flexctl_t *ctl, const flexctl_weights_t *weights)
{
    const flexctl_params_t *p = ctl->params;
    const uint32_t n_hidden = p->hidden_units * FLEXCTL_COLUMNS; /* not COLUMNS: GCC's code differs (docs/misra.md) */
    const uint32_t n_output = p->hidden_units + 1u;
    const int64_t lim = p->master_limit_qm;
    uint32_t k;

    for (k = 0u; k < n_hidden; ++k) {
        if ((weights->hidden_qm[k] > lim) || (weights->hidden_qm[k] < -lim)) {
            return FLEXCTL_ERR_WEIGHTS;
        }
    }
    for (k = 0u; k < n_output; ++k) {
        if ((weights->output_qm[k] > lim) || (weights->output_qm[k] < -lim)) {
            return FLEXCTL_ERR_WEIGHTS;
        }
    }
    for (k = 0u; k < n_hidden; ++k) {
        ctl->master.hidden_qm[k] = weights->hidden_qm[k];
        ctl->w_hidden_qw[k] = (int32_t)flexctl_rshift_round(weights->hidden_qm[k], p->master_shift);
    }
    for (k = 0u; k < n_output; ++k) {
        ctl->master.output_qm[k] = weights->output_qm[k];
        ctl->w_output_qw[k] = (int32_t)flexctl_rshift_round(weights->output_qm[k], p->master_shift);
    }
    seal_weights(ctl);
    flexctl_supervisor_snapshot(ctl);
    return FLEXCTL_OK;
}

void flexctl_get_status(const flexctl_t *ctl, flexctl_status_t *out)
{
    out->state = ctl->state;
    out->fault_code = ctl->fault_code;
    out->learning_enabled = ctl->learning_enabled;
    out->supervisor_law_active = ctl->supervisor.law_active;
    out->signal_frac_bits = ctl->params->signal_frac_bits;
    out->weight_crc32 = ctl->weight_crc32;
    out->torque_clamps = ctl->torque_clamps;
    out->saturations = ctl->saturations;
    out->sensor_timeouts = ctl->sensor_timeouts;
    out->faults = ctl->faults;
    out->learn_steps = ctl->learn_steps;
    out->cost_tip_qs = ctl->cost_tip_qs;
    out->cost_torque_qs = ctl->cost_torque_qs;
    out->cost_velocity_qs = ctl->cost_velocity_qs;
    out->cost_strain_rate_qs = ctl->cost_strain_rate_qs;
    out->e_tip_qs = ctl->e_tip_qs;
    out->v_hub_qs = ctl->v_hub_qs;
    out->dj_dtau_qs = ctl->dj_dtau_qs;
    out->tau_prev_qs = ctl->tau_prev_qs;
    out->torque_q15 = ctl->torque_prev_q15;
    out->cost_filtered_qs = ctl->supervisor.cost_filtered_qs;
    out->supervisor_freezes = ctl->supervisor.freezes;
    out->supervisor_fallbacks = ctl->supervisor.fallbacks;
    out->supervisor_crc_mismatches = ctl->supervisor.crc_mismatches;
}

static int gain_valid(fixed_gain_t g)
{
    return (g.shift <= 62u) && (g.mant != INT32_MIN);
}

int flexctl_set_gains(flexctl_t *ctl, const flexctl_gains_t *gains)
{
    if ((ctl->state != FLEXCTL_STATE_INIT) && (ctl->state != FLEXCTL_STATE_READY)) {
        return FLEXCTL_ERR_STATE;
    }
    if (!gain_valid(gains->half_q) || !gain_valid(gains->half_r) || !gain_valid(gains->half_s) ||
        !gain_valid(gains->grad_e) || !gain_valid(gains->grad_tau) || !gain_valid(gains->grad_v) ||
        !gain_valid(gains->learning_rate) || !gain_valid(gains->blend_tip) || !gain_valid(gains->blend_hub) ||
        !gain_valid(gains->half_w) || !gain_valid(gains->grad_w)) {
        return FLEXCTL_ERR_GAIN;
    }
    ctl->gains = *gains;
    return FLEXCTL_OK;
}

void flexctl_get_gains(const flexctl_t *ctl, flexctl_gains_t *out)
{
    *out = ctl->gains;
}

int flexctl_reset_weights(flexctl_t *ctl)
{
    if (ctl->state == FLEXCTL_STATE_RUN) {
        return FLEXCTL_ERR_STATE;
    }
    return flexctl_restore_weights(ctl, ctl->initial_weights);
}
